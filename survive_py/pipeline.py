"""The decoding pipeline: a capture file (or any frame source) in, one stream of typed events out.

``open_capture(path)`` chooses the reader by the file's content, not its name (a usbmon pcap named
``.rec.gz`` is read as a pcap).  ``Capture.batches()`` yields the events as numpy columns (the fast
path), ``Capture.events()`` as typed objects in capture order; neither raises for a damaged
file: a truncated or corrupt stream ends the iteration after the last good event and leaves the
error in ``Capture.fault`` (and its text among the capture's warnings).  A file that is no capture at all raises
``NotACaptureError`` from ``open_capture``.

Live devices go through the very same decoder: ``open_live(source)`` is a ``Capture`` over a live
frame source (``survive_py.sources.live.UsbLiveSource``, or ``open_live_source(usb_replay=...)``),
and ``live_events()`` yields its decoded events one by one (the input ``TrackerPipeline.push``
takes).  While a live capture runs, a device whose decoder finds LH2 light while it is in raw0 is
asked to switch to raw1 (``request_light_mode``), as libsurvive's driver does.
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from enum import Enum

from decoder.columns import EventColumns, in_order
from decoder.config import DeviceConfig
from decoder.errors import MalformedReportWarning
from decoder.light import LightDecoder
from decoder.router import FrameRouter
from survive_py.sources.byte_stream import peek
from survive_py.sources.errors import CaptureError, CaptureWarning, NotACaptureError, SkippedBytesWarning
from survive_py.sources.live_batches import LiveFrameReader
from survive_py.sources.pcap import UsbmonCapture, is_pcap_header, non_usbmon_linktype
from survive_py.sources.rec import RecordingReader, looks_like_rec

# kinds whose second field is the 64-bit timecode
_TIMED = frozenset({"imu", "pulse", "sync", "sweep", "lfsr", "button", "input", "battery", "disconnect"})
_LIGHT = frozenset({"pulse", "sync", "sweep"})


class CaptureFormat(Enum):
    USBMON_PCAP = "usbmon-pcap"
    LIBSURVIVE_REC = "libsurvive-rec"
    LIVE = "live"  # frames from devices (or the pyusb replay backend), not a file


def detect_format(path: str | os.PathLike[str]) -> CaptureFormat:
    """The capture's format from its first bytes (after gunzip when compressed)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise NotACaptureError(path, -1, "no such file")
    head = peek(path, 256)
    if not head:
        raise NotACaptureError(path, 0, "empty (or unreadable) file")
    if is_pcap_header(head):
        why = non_usbmon_linktype(head)
        if why is not None:
            raise NotACaptureError(path, 20, why)
        return CaptureFormat.USBMON_PCAP
    if head[:4] == b"\x0a\x0d\x0d\x0a":
        raise NotACaptureError(path, 0, "pcapng is not supported; save the capture as libpcap (.pcap)")
    if looks_like_rec(head):
        return CaptureFormat.LIBSURVIVE_REC
    raise NotACaptureError(path, 0, "neither a usbmon pcap nor a libsurvive recording")


@dataclass
class DeviceSummary:
    name: str
    vid: int = 0
    pid: int = 0
    config: DeviceConfig | None = None
    counts: Counter = field(default_factory=Counter)
    first_timecode: int = -1
    last_timecode: int = -1


class Capture:
    """A capture file (or, with ``source=``, a live frame source) being decoded.  Iterate
    ``events()`` once; then read the summaries.

    Every warning of its reader and decoders (damaged records skipped, malformed reports, skipped
    byte ranges) is collected here rather than raised through ``warnings``: ``warnings`` counts them
    by type, ``first_warnings`` holds the texts of the first ``warning_limit``, ``skipped_bytes`` the
    ``SkippedBytesWarning`` objects (offsets in the decompressed stream)."""

    def __init__(self, path: str | os.PathLike[str], fmt: CaptureFormat, *, light: bool = True,
                 warning_limit: int = 20, source=None) -> None:
        self.path = os.fspath(path)
        self.format = fmt
        self.light = light
        self.fault: CaptureError | None = None
        self.warnings: Counter[str] = Counter()
        self.first_warnings: list[str] = []
        self.skipped_bytes: list[SkippedBytesWarning] = []  # the ranges the reader skipped (its first 20)
        self.warning_limit = warning_limit
        self.devices: dict[str, DeviceSummary] = {}
        self.light_decoders: dict[str, object] = {}
        self._reader: UsbmonCapture | RecordingReader | LiveFrameReader
        self.router: FrameRouter | None = None
        self._n_identified = 0
        self.source = source
        self._mode_asked: set[str] = set()
        if fmt is CaptureFormat.LIVE:
            if source is None:
                raise ValueError("a live capture needs its source")
            self._reader = LiveFrameReader(source)
            self.router = FrameRouter(on_warning=self._on_warning)
            self._register_live_devices()
        elif fmt is CaptureFormat.USBMON_PCAP:
            self._reader = UsbmonCapture(self.path, on_warning=self._on_warning)
            self.router = FrameRouter(on_warning=self._on_warning)
            for d in self._reader.devices:  # name devices in the .usbdevs order, as libsurvive does
                key = f"{d.bus}:{d.address}"
                dec = self.router.add_device(key, d.vid, d.pid, d.codename)
                if dec is not None:
                    self.devices[dec.name] = DeviceSummary(dec.name, d.vid, d.pid)
        else:
            self._reader = RecordingReader(self.path)

    # -- live sources ----------------------------------------------------------------------------
    def _register_live_devices(self) -> None:
        """Devices the live source found, named in its order (before their first frame)."""
        router = self.router
        for d in self.source.devices():
            key = d.key
            if key in router.decoders:  # type: ignore[union-attr]
                continue
            dec = router.add_device(key, d.vid, d.pid, d.codename)  # type: ignore[union-attr]
            if dec is not None:
                self.devices.setdefault(dec.name, DeviceSummary(dec.name, d.vid, d.pid))

    def _live_feedback(self) -> None:
        """Ask raw0 devices that see LH2 light for raw1 (once per device)."""
        ask = getattr(self.source, "request_light_mode", None)
        if ask is None:
            return
        for key, dec in self.router.decoders.items():  # type: ignore[union-attr]
            if (dec is not None and key not in self._mode_asked and dec.generation == 2
                    and dec.light_mode == "raw0" and (dec.cls.is_rf or dec.cls.prefix in ("T2", "HMD"))):
                self._mode_asked.add(key)
                ask(key, True)

    def stop(self) -> None:
        """End a live capture's iteration after the current batch."""
        if isinstance(self._reader, LiveFrameReader):
            self._reader.stop()

    # -- warnings ------------------------------------------------------------------------------
    def _on_warning(self, w: MalformedReportWarning | Warning) -> None:
        key = type(w).__name__
        self.warnings[key] += 1
        if isinstance(w, SkippedBytesWarning):
            self.skipped_bytes.append(w)
        if len(self.first_warnings) < self.warning_limit:
            self.first_warnings.append(str(w))

    # -- properties ------------------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        r = self._reader
        if r.first_time_s is None or r.last_time_s is None:
            return 0.0
        return float(r.last_time_s - r.first_time_s)

    @property
    def bytes_read(self) -> int:
        return self._reader.bytes_read

    @property
    def truncated(self) -> bool:
        return self.fault is not None

    # -- iteration -------------------------------------------------------------------------------
    def batches(self) -> Iterator[tuple[list[EventColumns], list[tuple[int, object]]]]:
        """The fast path: the capture in stretches, each as event columns (IMU, pulses, syncs,
        sweeps and, with light decoding, angles and OOTX calibrations) plus ``(order key, event)``
        objects for the rare kinds.  Summaries (``devices``) are updated as it goes.  A fault ends
        the iteration (``fault``) after everything before it was delivered.

        With light decoding on, a recording's own angle lines (libsurvive's ``A``/``B``) of a
        device are replaced by the angles decoded from its raw light lines when it has them (the
        reader leaves them out: ``RecordingReader.angles_from_raw_light``)."""
        try:
            if isinstance(self._reader, (UsbmonCapture, LiveFrameReader)):
                feed = self.router.feed_batch  # type: ignore[union-attr]
                live = isinstance(self._reader, LiveFrameReader)
                for batch, controls in self._reader.batches():
                    if live:
                        self._register_live_devices()
                    cols, objs = feed(batch, controls)
                    if len(self.router.identified) != self._n_identified:  # type: ignore[union-attr]
                        self._add_identified()
                    if live:
                        self._live_feedback()
                    self._count(cols, objs)
                    if self.light:
                        cols = self._decode_light(cols, objs)
                    yield cols, objs
            else:
                self._reader.angles_from_raw_light = self.light
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", CaptureWarning)
                    for cols, objs in self._reader.batches():
                        self._count(cols, objs)
                        if self.light:
                            cols = self._decode_light(cols, objs)
                        yield cols, objs
                if self._reader.bad_lines:
                    self.warnings["RecLineWarning"] += self._reader.bad_lines
        except CaptureError as exc:
            self.fault = exc
            self._on_warning(CaptureWarning(str(exc)))
        if self.router is not None and self.router.unknown_devices:
            names = ", ".join(sorted(self.router.unknown_devices))
            self._on_warning(CaptureWarning(
                f"{self.path}: frames of devices {names} were not decoded: no .usbdevs companion names them "
                "as lighthouse hardware"))

    def _add_identified(self) -> None:
        """Summaries (VID:PID of the class found) for devices named from their own data."""
        router = self.router
        assert router is not None
        for key, name in router.identified.items():
            dec = router.decoders[key]
            s = self._summary(name)
            if dec is not None and not (s.vid or s.pid):
                s.vid, s.pid = dec.cls.vid, dec.cls.pid
        self._n_identified = len(router.identified)

    def _decode_light(self, cols: list[EventColumns], objs: list[tuple[int, object]]) -> list[EventColumns]:
        """Angles and OOTX calibrations from the light columns, per device (``LightDecoder``)."""
        by_dev: dict[str, list[EventColumns]] = {}
        for c in cols:
            if c.kind in _LIGHT:
                by_dev.setdefault(c.device, []).append(c)
        if not by_dev:
            return cols
        out = list(cols)
        for dev, light_cols in by_dev.items():
            ld = self.light_decoders.get(dev)
            if ld is None:
                s = self._summary(dev)
                n = s.config.sensor_count if s.config is not None else None
                ld = self.light_decoders[dev] = LightDecoder(dev, n)
            for lc in ld.push_columns(*light_cols):  # type: ignore[attr-defined]
                if len(lc):
                    out.append(lc)
                    self._summary(dev).counts[lc.kind] += len(lc)
        return out

    def _summary(self, dev: str) -> DeviceSummary:
        s = self.devices.get(dev)
        if s is None:
            s = self.devices[dev] = DeviceSummary(dev)
        return s

    def _count(self, cols: list[EventColumns], objs: list[tuple[int, object]]) -> None:
        for c in cols:
            s = self._summary(c.device)
            s.counts[c.kind] += len(c)
            tc = c.cols.get("timecode")
            if tc is None or not len(tc):
                continue
            lo, hi = int(tc.min()), int(tc.max())
            if s.first_timecode < 0 or lo < s.first_timecode:
                s.first_timecode = lo
            s.last_timecode = max(s.last_timecode, hi)
        for _, ev in objs:
            s = self._summary(ev.device)  # type: ignore[attr-defined]
            s.counts[ev.kind] += 1  # type: ignore[attr-defined]
            if ev.kind == "config":  # type: ignore[attr-defined]
                s.config = ev.config  # type: ignore[attr-defined]
            elif ev.kind in _TIMED:  # type: ignore[attr-defined]
                tc = ev[1]  # type: ignore[index]
                if s.first_timecode < 0:
                    s.first_timecode = tc
                s.last_timecode = max(s.last_timecode, tc)

    def events(self, kinds: Iterable[str] | None = None) -> Iterator[object]:
        """Every event as an object in capture order (``kinds`` filters by ``event.kind``), angles
        and OOTX calibrations included when light decoding is on."""
        want = set(kinds) if kinds is not None else None
        for cols, objs in self.batches():
            if want is not None:
                cols = [c for c in cols if c.kind in want]
                objs = [o for o in objs if o[1].kind in want]  # type: ignore[attr-defined]
            yield from in_order(cols, objs)

    def drain(self, on_event: Callable[[object], None] | None = None) -> None:
        """Decode the whole capture (for summaries), optionally calling ``on_event``."""
        for ev in self.events():
            if on_event is not None:
                on_event(ev)


def open_capture(path: str | os.PathLike[str], *, light: bool = True) -> Capture:
    """Open a capture for decoding; raises ``NotACaptureError`` if it is none."""
    return Capture(path, detect_format(path), light=light)


def open_live(source=None, *, usb_replay: str | os.PathLike[str] | None = None, speed: float = 0.0,
              light: bool = True, tap: Callable[[list], None] | None = None) -> Capture:
    """A ``Capture`` over live devices: ``source`` (a ``UsbLiveSource`` or anything with its
    ``devices()``, ``poll(timeout_s)`` and ``ended``), else the devices on the bus, or with
    ``usb_replay`` a capture played back through the pyusb replay backend (``speed`` 1 = real
    time, 0 = at once).  ``tap`` is called with every list of raw frames as it arrives, before
    decoding.  Close the source (``cap.source.close()``) when done."""
    if source is None:
        from survive_py.sources.live import open_live_source

        source = open_live_source(None if usb_replay is None else os.fspath(usb_replay), speed=speed)
    name = f"usb-replay:{os.fspath(usb_replay)}" if usb_replay is not None else "live"
    cap = Capture(name, CaptureFormat.LIVE, light=light, source=source)
    cap._reader.tap = tap  # type: ignore[union-attr]
    return cap


def live_events(kinds: Iterable[str] | None = None, *, usb_replay: str | os.PathLike[str] | None = None,
                speed: float = 0.0, light: bool = True) -> Iterator[object]:
    """Decoded events from live devices (or ``usb_replay``), one by one as they are decoded: the
    same typed objects ``Capture.events`` gives for a file, ready for ``TrackerPipeline.push``.
    The devices are released when the generator is closed or played out."""
    cap = open_live(usb_replay=usb_replay, speed=speed, light=light)
    try:
        yield from cap.events(kinds)
    finally:
        cap.source.close()
