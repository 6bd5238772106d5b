"""Fixtures and helpers for the light-decoding tests (angles, OOTX) on real captures.

The captures live in ``<repo>/../shared/captures`` and are never copied into the repository; the
``captures_dir`` fixture skips with a reason when the folder is absent.  ``decode_recording``
feeds a libsurvive recording's own raw light events (``C``, ``Y``, ``W`` lines) through
``LightDecoder`` and returns our angles and calibrations next to the recording's ``A`` / ``B``
lines (libsurvive's angles); ``decode_recording_columns`` does the same through
``LightDecoder.push_columns`` in chunks of chosen sizes.  Both are cached per session, and each
file is read once.
"""

from __future__ import annotations

import json
import random
import re
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from decoder.columns import EventColumns, in_order
from decoder.events import DeviceConfigEvent, Lh2Sweep, Lh2Sync, LightPulse, OotxEvent, SweepAngle
from decoder.light import LightDecoder
from survive_py.sources.errors import CaptureError
from survive_py.sources.rec import RecordingReader

CAPTURES = (Path(__file__).resolve().parents[2] / ".." / "shared" / "captures").resolve()

ANGLE_TOLERANCE_RAD = 1e-5


@pytest.fixture(scope="session")
def captures_dir() -> Path:
    if not CAPTURES.is_dir():
        pytest.skip("../shared/captures not found")
    return CAPTURES


def capture(captures_dir: Path, name: str) -> Path:
    p = captures_dir / name
    if not p.exists():
        pytest.skip(f"{name} not found in ../shared/captures")
    return p


Key = tuple[str, int, int, int, int, int]  # device, gen, lighthouse, sensor, axis, timecode


@dataclass
class Decoded:
    ours: dict[Key, float] = field(default_factory=dict)
    oracle: dict[Key, float] = field(default_factory=dict)
    ootx: list[OotxEvent] = field(default_factory=list)
    decoders: dict[str, LightDecoder] = field(default_factory=dict)
    fault: Exception | None = None
    outputs: dict[str, list] = field(default_factory=dict)  # per device, every output in order

    def matched_share(self) -> float:
        """Share of the oracle's angles that we reproduce (same key, |difference| < 1e-5 rad)."""
        ours = self.ours
        good = sum(1 for k, a in self.oracle.items() if k in ours and abs(ours[k] - a) < ANGLE_TOLERANCE_RAD)
        return good / len(self.oracle)

    def extra(self) -> list[Key]:
        """Our angles that the oracle lacks."""
        return [k for k in self.ours if k not in self.oracle]


_CACHE: dict[tuple[str, bool, float | None], Decoded] = {}

LIGHT_KINDS = {LightPulse: "pulse", Lh2Sync: "sync", Lh2Sweep: "sweep"}
# column dtypes of the test batches: narrower than int64 on purpose (the decoder converts)
_COLUMN_DTYPES = {"timecode": np.int64, "sensor": np.int16, "hw_sensor": np.int16, "length": np.int32,
                  "channel": np.int16, "ootx": np.int8, "gen": np.int8, "half_clock": np.int8}


@dataclass
class DeviceLight:
    """One device's raw light events of a recording, in capture order; ``order`` = line index."""

    device: str
    sensor_count: int | None
    events: list = field(default_factory=list)
    order: list[int] = field(default_factory=list)
    _columns: dict[str, EventColumns] | None = None

    def columns(self) -> dict[str, EventColumns]:
        """The events as one ``EventColumns`` batch per kind."""
        if self._columns is None:
            by_kind: dict[str, tuple[list, list]] = {}
            for o, ev in zip(self.order, self.events):
                evs, ords = by_kind.setdefault(LIGHT_KINDS[type(ev)], ([], []))
                evs.append(ev)
                ords.append(o)
            cols = {}
            for kind, (evs, ords) in by_kind.items():
                fields = [f for f in type(evs[0])._fields if f != "device"]
                cols[kind] = EventColumns(kind, self.device, np.array(ords, np.int64), {
                    f: np.array([getattr(e, f) for e in evs], _COLUMN_DTYPES[f]) for f in fields})
            self._columns = cols
        return self._columns


@dataclass
class Recording:
    light: list = field(default_factory=list)            # (order, event), every device
    devices: dict[str, DeviceLight] = field(default_factory=dict)
    oracle: list = field(default_factory=list)           # (order, SweepAngle) of the A / B lines
    fault: Exception | None = None


_READ: dict[str, Recording] = {}


def read_recording(path: Path) -> Recording:
    """A recording's raw light events (``C``, ``Y``, ``W`` lines) per device with the sensor count
    known when the device's first one came, and its angle lines; cached."""
    key = str(path)
    if key in _READ:
        return _READ[key]
    rec = Recording()
    sensors: dict[str, int] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            for i, ev in enumerate(RecordingReader(path)):
                k = type(ev)
                if k is LightPulse or k is Lh2Sync or k is Lh2Sweep:
                    dev = ev.device
                    d = rec.devices.get(dev)
                    if d is None:
                        d = rec.devices[dev] = DeviceLight(dev, sensors.get(dev))
                    d.events.append(ev)
                    d.order.append(i)
                    rec.light.append((i, ev))
                elif k is SweepAngle:
                    rec.oracle.append((i, ev))
                elif k is DeviceConfigEvent:
                    sensors[ev.device] = ev.config.sensor_count
        except CaptureError as exc:  # a truncated stream (lh2_test_cal.rec.gz): keep what came before
            rec.fault = exc
    _READ[key] = rec
    return rec


def _key(r) -> Key:
    return (r.device, r.gen, r.lighthouse, r.sensor, r.axis, r.timecode)


def decode_recording(path: Path, *, lh1_legacy: bool = False, max_seconds: float | None = None) -> Decoded:
    """Our angles and OOTX from a recording's raw light lines, one ``LightDecoder.push`` per event,
    and its own angle lines.  ``outputs[device]`` lists every output of that device in order.

    ``max_seconds``: stop after that much device time (48 MHz ticks) of light per device."""
    key = (str(path), lh1_legacy, max_seconds)
    if key in _CACHE:
        return _CACHE[key]
    rec = read_recording(path)
    out = Decoded(fault=rec.fault)
    first: dict[str, int] = {}
    limit = None if max_seconds is None else int(max_seconds * 48e6)
    for _, ev in rec.light:
        dev = ev.device
        if limit is not None:
            t0 = first.setdefault(dev, ev.timecode)
            if ev.timecode - t0 > limit:
                continue
        d = out.decoders.get(dev)
        if d is None:
            d = out.decoders[dev] = LightDecoder(dev, rec.devices[dev].sensor_count, lh1_legacy=lh1_legacy)
        res = d.push(ev)
        if res:
            out.outputs.setdefault(dev, []).extend(res)
        for r in res:
            if type(r) is SweepAngle:
                out.ours[_key(r)] = r.angle
            else:
                out.ootx.append(r)
    for _, ev in rec.oracle:
        if limit is not None:
            t0 = first.get(ev.device)
            if t0 is None or ev.timecode - t0 > limit:
                continue
        out.oracle[_key(ev)] = ev.angle
    _CACHE[key] = out
    return out


def chunk_bounds(n: int, chunking: str) -> list[tuple[int, int]]:
    """Event index ranges ``[a, b)`` covering ``0..n``: ``whole`` (one), ``ones`` (the first 2000
    events one at a time, then the rest at once), ``random`` (seeded sizes from 1 to 20000)."""
    if chunking == "whole":
        return [(0, n)]
    if chunking == "ones":
        k = min(n, 2000)
        return [(i, i + 1) for i in range(k)] + ([(k, n)] if k < n else [])
    rng = random.Random(n)
    sizes = (1, 1, 2, 3, 5, 17, 64, 333, 1000, 4095, 4097, 20000)
    out, a = [], 0
    while a < n:
        b = min(n, a + rng.choice(sizes))
        out.append((a, b))
        a = b
    return out


def slice_columns(d: DeviceLight, a: int, b: int) -> list[EventColumns]:
    """The batches (one per kind) holding device events ``a..b-1``."""
    lo, hi = d.order[a], d.order[b - 1]
    out = []
    for c in d.columns().values():
        i = int(np.searchsorted(c.order, lo, "left"))
        j = int(np.searchsorted(c.order, hi, "right"))
        if j > i:
            out.append(EventColumns(c.kind, c.device, c.order[i:j], {f: v[i:j] for f, v in c.cols.items()}))
    return out


def decode_recording_columns(path: Path, *, lh1_legacy: bool = False, chunking: str = "whole",
                             reverse: bool = False) -> Decoded:
    """As :func:`decode_recording` through ``LightDecoder.push_columns``, each device's events cut
    into chunks by ``chunking`` (see :func:`chunk_bounds`); ``reverse`` passes each chunk's batches
    in reverse kind order (sweeps before syncs).  ``outputs[device]`` lists the outputs merged in
    order (angles before calibrations on equal order)."""
    key = (f"columns:{chunking}:{reverse}:{path}", lh1_legacy, None)
    if key in _CACHE:
        return _CACHE[key]
    rec = read_recording(path)
    out = Decoded(fault=rec.fault)
    for dev, d in rec.devices.items():
        dec = out.decoders[dev] = LightDecoder(dev, d.sensor_count, lh1_legacy=lh1_legacy)
        seq: list = []
        for a, b in chunk_bounds(len(d.events), chunking):
            batches = slice_columns(d, a, b)
            if reverse:
                batches.reverse()
            res = dec.push_columns(*batches)
            assert res and res[0].kind == "angle" and all(r.device == dev for r in res)
            seq.extend(in_order(res))
        out.outputs[dev] = seq
        for r in seq:
            if type(r) is SweepAngle:
                out.ours[_key(r)] = r.angle
            else:
                out.ootx.append(r)
    for _, ev in rec.oracle:
        out.oracle[_key(ev)] = ev.angle
    _CACHE[key] = out
    return out


def decode_capture_pipeline(path: Path) -> Decoded:
    """Our angles and OOTX from a raw USB capture through ``survive_py.pipeline`` (the report
    decoder, then ``LightDecoder``).  Keys carry the timecode's low 32 bits: the pcap's 64-bit
    extension and a recording's start from different epochs."""
    key = ("pipeline:" + str(path), False, None)
    if key in _CACHE:
        return _CACHE[key]
    from survive_py.pipeline import open_capture

    out = Decoded()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cap = open_capture(path)
        for ev in cap.events():
            k = type(ev)
            if k is SweepAngle:
                out.ours[(ev.device, ev.gen, ev.lighthouse, ev.sensor, ev.axis, ev.timecode & 0xFFFFFFFF)] = ev.angle
            elif k is OotxEvent:
                out.ootx.append(ev)
        out.decoders = dict(cap.light_decoders)  # type: ignore[arg-type]
        out.fault = cap.fault
    _CACHE[key] = out
    return out


def oracle_angles(path: Path) -> dict[Key, float]:
    """A recording's ``A`` / ``B`` angles keyed with the timecode's low 32 bits."""
    d = decode_recording(path)
    return {k[:5] + (k[5] & 0xFFFFFFFF,): a for k, a in d.oracle.items()}


# ---------------------------------------------------------------- libsurvive's .json companions
def read_libsurvive_json(path: Path) -> dict[str, dict[str, object]]:
    """The ``lighthouseN`` blocks of a libsurvive config (not strict JSON: ``"key":"value",``
    lines and ``"lighthouseN":{...}`` blocks without enclosing braces or commas between blocks);
    values stay strings as printed."""
    text = path.read_text()
    out: dict[str, dict[str, object]] = {}
    for m in re.finditer(r'"(lighthouse\d+)"\s*:\s*\{(.*?)\}', text, re.S):
        block: dict[str, object] = {}
        for km in re.finditer(r'"(\w+)"\s*:\s*(\[[^\]]*\]|"[^"]*")', m.group(2)):
            block[km.group(1)] = json.loads(km.group(2))
        out[m.group(1)] = block
    return out


JSON_FIELDS = {"fcalphase": "phase", "fcaltilt": "tilt", "fcalcurve": "curve", "fcalgibpha": "gibphase",
               "fcalgibmag": "gibmag", "fcalogeephase": "ogeephase", "fcalogeemag": "ogeemag"}


def equal_to_printed_precision(ours: float, printed: str) -> bool:
    """``ours`` printed with as many decimals as ``printed`` gives ``printed``.

    libsurvive prints its calibration with ``%f`` (6 decimals); configs that it re-read and saved
    again (``tracker-cal-attempt``, ``haagh-tracking``) print the float32 of that 6-decimal value
    with 12 decimals, so that form is accepted too."""
    dec = len(printed.split(".")[1]) if "." in printed else 0
    if f"{ours:.{dec}f}" == printed:
        return True
    f32 = struct.unpack("<f", struct.pack("<f", float(f"{ours:.6f}")))[0]
    return f"{f32:.{dec}f}" == printed


class LightTools:
    """The helpers above, handed to tests as the ``light_tools`` fixture (test modules here are
    not a package, so they cannot import this conftest)."""

    ANGLE_TOLERANCE_RAD = ANGLE_TOLERANCE_RAD
    JSON_FIELDS = JSON_FIELDS

    def __init__(self, root: Path) -> None:
        self.root = root

    def path(self, name: str) -> Path:
        return capture(self.root, name)

    def decode(self, name: str, **kw) -> Decoded:
        return decode_recording(self.path(name), **kw)

    def decode_columns(self, name: str, **kw) -> Decoded:
        return decode_recording_columns(self.path(name), **kw)

    read_recording = staticmethod(read_recording)
    chunk_bounds = staticmethod(chunk_bounds)
    slice_columns = staticmethod(slice_columns)

    def decode_pipeline(self, pcap: str, oracle_rec: str) -> Decoded:
        """``pcap`` through the pipeline, with ``oracle_rec``'s angles as the oracle."""
        d = decode_capture_pipeline(self.path(pcap))
        res = Decoded(ours=d.ours, oracle=oracle_angles(self.path(oracle_rec)), ootx=d.ootx,
                      decoders=d.decoders, fault=d.fault)
        return res

    read_json = staticmethod(read_libsurvive_json)
    equal_to_printed_precision = staticmethod(equal_to_printed_precision)


@pytest.fixture(scope="session")
def light_tools(captures_dir: Path) -> LightTools:
    return LightTools(captures_dir)
