"""A capture's host clock against a device's clock: which device timecode a robot log's time means.

A robot log gives times in seconds on the capture's host clock, counted from the capture's first
record: for a usbmon pcap the packet time since its first packet, for a libsurvive recording its first
column (libsurvive starts it at 0). The device's poses carry its own clock (48 MHz ticks, 64-bit).
``HostClock`` is the straight-line fit ``host_s = offset_s + rate * timecode / 48e6`` over every IMU
sample of the device (the host receives each a USB transfer after the device stamps it, so the fit
includes that latency, a fraction of a millisecond).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.errors import InsufficientDataError
from solver.se3 import ArrayF
from solver.units import TICKS_PER_SECOND



@dataclass(frozen=True)
class HostClock:
    """``host_s = offset_s + rate * (timecode - timecode0) / 48e6`` for one device; ``rms_s`` is the fit's
    scatter (seconds), ``samples`` how many IMU samples it used."""

    device: str
    timecode0: int
    offset_s: float
    rate: float
    rms_s: float
    samples: int

    def host_s(self, timecode: ArrayF | int) -> ArrayF:
        """Host seconds (since the capture's first record) of device timecodes."""
        return self.offset_s + self.rate * (np.asarray(timecode, dtype=np.float64) - self.timecode0) / TICKS_PER_SECOND

    def timecode(self, host_s: ArrayF | float) -> ArrayF:
        """Device timecodes (float ticks) of host seconds."""
        return self.timecode0 + (np.asarray(host_s, dtype=np.float64) - self.offset_s) / self.rate * TICKS_PER_SECOND


def fit_host_clock(device: str, timecode: ArrayF, host_s: ArrayF) -> HostClock:
    """Least-squares line through ``(timecode, host_s)`` pairs (at least two, distinct times)."""
    tc = np.asarray(timecode, dtype=np.int64)
    h = np.asarray(host_s, dtype=np.float64)
    if tc.size < 2 or int(tc.max() - tc.min()) == 0:
        raise InsufficientDataError(f"{device}: too few IMU samples to relate its clock to the host's")
    tc0 = int(tc[0])
    x = (tc - tc0).astype(np.float64) / TICKS_PER_SECOND
    A = np.stack([np.ones_like(x), x], axis=1)
    (off, rate), *_ = np.linalg.lstsq(A, h, rcond=None)
    rms = float(np.sqrt(np.mean((A @ np.array([off, rate]) - h) ** 2)))
    return HostClock(device, tc0, float(off), float(rate), rms, int(tc.size))


def _pcap_pairs(path: str) -> dict[str, tuple[list[np.ndarray], list[np.ndarray]]]:
    from decoder.router import FrameRouter
    from survive_py.sources.pcap import UsbmonCapture

    reader = UsbmonCapture(path)
    router = FrameRouter()
    for d in reader.devices:
        router.add_device(f"{d.bus}:{d.address}", d.vid, d.pid, d.codename)
    pairs: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    first: float | None = None
    for batch, controls in reader.batches():
        if first is None:
            first = reader.first_time_s
        cols, _ = router.feed_batch(batch, controls)
        idx = np.asarray(batch.index, dtype=np.int64)
        order = np.argsort(idx, kind="stable")
        for c in cols:
            if c.kind != "imu" or not len(c):
                continue
            frame = np.asarray(c.order, dtype=np.int64) >> 8
            k = order[np.clip(np.searchsorted(idx[order], frame), 0, len(idx) - 1)]
            ok = idx[k] == frame
            tcs, hs = pairs.setdefault(c.device, ([], []))
            tcs.append(np.asarray(c.cols["timecode"], dtype=np.int64)[ok])
            hs.append(np.asarray(batch.host_time_s, dtype=np.float64)[k[ok]] - (first or 0.0))
    return pairs


def _lines(fh):
    """Lines of a file, ending quietly where a truncated gzip stream ends (the tracking reports that)."""
    try:
        yield from fh
    except (EOFError, OSError):
        return


def _rec_pairs(path: str) -> dict[str, tuple[list[np.ndarray], list[np.ndarray]]]:
    """IMU lines of a libsurvive recording: ``TIME DEVICE I|i MASK TIMECODE ...``."""
    import gzip

    from survive_py.sources.byte_stream import is_gzip

    pairs: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    acc: dict[str, tuple[list[int], list[float]]] = {}
    with (gzip.open(path, "rb") if is_gzip(path) else open(path, "rb")) as fh:
        for raw in _lines(fh):
            f = raw.split()
            if len(f) < 5 or f[2] not in (b"I", b"i"):
                continue
            try:
                t, tc = float(f[0]), int(f[4])
            except ValueError:
                continue
            if not math.isfinite(t):
                continue
            lst = acc.setdefault(f[1].decode("utf-8", "replace"), ([], []))
            lst[0].append(tc)
            lst[1].append(t)
    for dev, (tcs, hs) in acc.items():
        raw = np.asarray(tcs, dtype=np.int64)
        # 32-bit wraps as the decoder extends them
        d = np.diff(raw)
        ext = raw + np.concatenate([[0], np.cumsum(np.where(d < -(1 << 31), 1 << 32, 0))])
        pairs[dev] = ([ext], [np.asarray(hs)])
    return pairs


def capture_host_clock(path: str | Path, device: str) -> HostClock:
    """The host clock of ``device`` in a capture (usbmon pcap or libsurvive recording)."""
    from survive_py.pipeline import CaptureFormat, detect_format

    p = str(path)
    pairs = _pcap_pairs(p) if detect_format(p) is CaptureFormat.USBMON_PCAP else _rec_pairs(p)
    if device not in pairs:
        raise InsufficientDataError(f"{p}: no IMU samples of {device}; cannot relate its clock to the host's")
    tcs, hs = pairs[device]
    return fit_host_clock(device, np.concatenate(tcs), np.concatenate(hs))
