"""libsurvive recordings (``.rec`` / ``.rec.gz``, section 4 of the protocol reference), streamed
line by line into the decoder's typed events.

A recording already holds decoded records, so it enters the pipeline after the USB layer: raw
IMU counts (``i``; ``I`` only where a device has no ``i`` lines), raw LH1 pulses (``C``), LH2 syncs
and sweeps (``Y``, ``W``), angles (``A``, ``B``), buttons, IMU scale modes, configurations,
disconnects; libsurvive's own estimates (``POSE``, ``LH_POSE``, ...) come as ``RecordedPose`` and
everything else as ``RecordLine``.  Both the old and the new line variants are read (IMU lines
with or without magnetometer fields, ``LH_POSE`` with or without an id).

The 32-bit timecodes of the file are extended to 64 bits per device and stream (IMU, light), the
same way the USB decoder extends the wire's.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterator
from typing import NamedTuple

from decoder.config import DeviceConfig, parse_config
from decoder.errors import ConfigError
from decoder.events import (
    ButtonEvent, DeviceConfigEvent, Disconnect, ImuSample, ImuScaleModes, Lh2Sweep, Lh2Sync,
    LightPulse, SweepAngle,
)
from decoder.imu import ImuScaler
from decoder.timecode import TimecodeExtender
from survive_py.sources.byte_stream import iter_chunks
from survive_py.sources.errors import CaptureWarning, NotACaptureError


class RecordedPose(NamedTuple):
    """A pose libsurvive wrote (``POSE``: a device's head frame in its world, floor offset removed;
    ``LH_POSE``: base station ``device`` = its index, ``lighthouse_id`` its OOTX id or -1).
    Position in metres, quaternion w-first."""

    device: str
    time_s: float
    position_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    what: str  # "POSE" or "LH_POSE" or "EXTERNAL_POSE"
    lighthouse_id: int = -1
    kind = "recorded_pose"


class RecordLine(NamedTuple):
    """Any other line, split into fields (``time_s``, device or tag, line type, the rest)."""

    device: str
    time_s: float
    type: str
    fields: tuple[str, ...]
    kind = "record"


class RecLineWarning(CaptureWarning):
    """A line of a recording that could not be parsed (skipped)."""


_BUTTON_ACTIONS = {3: "down", 2: "up", 5: "touch", 4: "untouch"}
_POSE_TYPES = {"POSE", "EXTERNAL_POSE"}


def looks_like_rec(head: bytes) -> bool:
    """A recording starts with a run time in seconds (``%0.6f`` or a C hex float) and a space."""
    first = head.split(b"\n", 1)[0].strip()
    parts = first.split(b" ", 2)
    if len(parts) < 2:
        return False
    try:
        float.fromhex(parts[0].decode("ascii")) if parts[0].startswith(b"0x") else float(parts[0])
    except (UnicodeDecodeError, ValueError):
        return False
    return True


def _time(s: str) -> float:
    return float.fromhex(s) if s.startswith(("0x", "-0x")) else float(s)


class _DeviceState:
    __slots__ = ("imu_tc", "light_tc", "scaler", "hw_to_sensor", "sensor_to_hw", "seen_raw_imu", "config")

    def __init__(self, name: str) -> None:
        self.imu_tc = TimecodeExtender()
        self.light_tc = TimecodeExtender()
        self.scaler = ImuScaler(is_hmd=name.startswith("HMD"))
        self.hw_to_sensor: dict[int, int] = {}
        self.sensor_to_hw: dict[int, int] = {}
        self.seen_raw_imu = False
        self.config: DeviceConfig | None = None


class RecordingReader:
    """A libsurvive recording. Iterate it for events.

    ``lines`` counts the lines read, ``bad_lines`` those skipped with a ``RecLineWarning``,
    ``configs`` maps device names to their ``DeviceConfig``, ``last_time_s`` is the last run time.
    A truncated or corrupt gzip stream raises after every complete line before it was yielded.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self.lines = 0
        self.bad_lines = 0
        self.first_time_s: float | None = None
        self.last_time_s: float | None = None
        self.configs: dict[str, DeviceConfig] = {}
        self._devs: dict[str, _DeviceState] = {}
        self.bytes_read = 0

    @property
    def json_companion(self) -> str | None:
        p = self.path + ".json"
        return p if os.path.exists(p) else None

    def _dev(self, name: str) -> _DeviceState:
        d = self._devs.get(name)
        if d is None:
            d = self._devs[name] = _DeviceState(name)
        return d

    def __iter__(self) -> Iterator[object]:
        rest = b""
        offset = 0
        checked = False
        for chunk in iter_chunks(self.path):
            data = rest + chunk
            lines = data.split(b"\n")
            rest = lines.pop()
            if not checked:
                checked = True
                if not looks_like_rec(data[:256]):
                    raise NotACaptureError(self.path, 0, "not a libsurvive recording (no run time at line start)")
            for raw in lines:
                line_off = offset
                offset += len(raw) + 1
                yield from self._line(raw, line_off)
            self.bytes_read = offset
        if not checked:
            raise NotACaptureError(self.path, 0, "empty file")
        if rest.strip():
            # The last line has no newline: complete at a clean end of file, cut short otherwise
            # (an exception from iter_chunks would have been raised above before we get here).
            yield from self._line(rest, offset)
            self.bytes_read = offset + len(rest)

    def _bad(self, off: int, why: str) -> None:
        self.bad_lines += 1
        warnings.warn(RecLineWarning(f"{self.path}: line at byte {off} skipped: {why}"), stacklevel=3)

    def _line(self, raw: bytes, off: int) -> Iterator[object]:
        self.lines += 1
        if b"\x00" in raw:
            raw = raw.replace(b"\x00", b"")
        try:
            text = raw.decode("utf-8", errors="replace").rstrip("\r")
        except Exception:  # pragma: no cover - decode with replace does not raise
            return
        if not text:
            return
        parts = text.split(" ", 3)
        if len(parts) < 3:
            self._bad(off, "fewer than 3 fields")
            return
        try:
            t = _time(parts[0])
        except ValueError:
            self._bad(off, f"bad run time {parts[0]!r}")
            return
        if self.first_time_s is None:
            self.first_time_s = t
        self.last_time_s = t
        dev, typ = parts[1], parts[2]
        rest = parts[3] if len(parts) > 3 else ""
        if typ == "CONFIG":
            try:
                cfg = parse_config(rest)
            except ConfigError as exc:
                self._bad(off, f"{dev} CONFIG: {exc}")
                return
            st = self._dev(dev)
            st.config = cfg
            st.scaler.set_config(cfg)
            st.hw_to_sensor = cfg.hw_to_sensor()
            st.sensor_to_hw = dict(enumerate(cfg.channel_map))
            self.configs[dev] = cfg
            yield DeviceConfigEvent(dev, cfg)
            return
        f = rest.split()
        try:
            ev = self._typed(dev, typ, f, t)
        except (ValueError, IndexError) as exc:
            self._bad(off, f"{dev} {typ}: {exc}")
            return
        if ev is not None:
            yield ev

    def _typed(self, dev: str, typ: str, f: list[str], t: float) -> object | None:
        if typ == "C":
            st = self._dev(dev)
            hw = int(f[0])
            return LightPulse(dev, st.light_tc(int(f[1]) & 0xFFFFFFFF), st.hw_to_sensor.get(hw, hw), hw, int(f[2]))
        if typ == "i" or typ == "I":
            st = self._dev(dev)
            if typ == "i":
                st.seen_raw_imu = True
            elif st.seen_raw_imu:
                return None
            vals = [float(x) for x in f[2:8]]
            tc = st.imu_tc(int(f[1]) & 0xFFFFFFFF)
            seq = int(float(f[-1])) if len(f) in (9, 12) else -1
            if typ == "i":
                raw = tuple(int(round(v)) for v in vals)
                acc, gyro = st.scaler(raw)
            else:
                raw = (0, 0, 0, 0, 0, 0)
                acc, gyro = tuple(vals[:3]), tuple(vals[3:6])
            return ImuSample(dev, tc, acc, gyro, raw, seq)  # type: ignore[arg-type]
        if typ == "W":
            st = self._dev(dev)
            sensor = int(f[1])
            return Lh2Sweep(dev, st.light_tc(int(f[2]) & 0xFFFFFFFF), int(f[0]), sensor,
                            st.sensor_to_hw.get(sensor, sensor), int(f[3]))
        if typ == "Y":
            st = self._dev(dev)
            return Lh2Sync(dev, st.light_tc(int(f[1]) & 0xFFFFFFFF), int(f[0]), int(f[2]), int(f[3]))
        if typ == "A":
            st = self._dev(dev)
            acode = int(f[1])
            angle = float(f[4])
            if not math.isfinite(angle):
                raise ValueError("non-finite angle")
            length_ticks = int(round(float(f[3]) * 48e6))
            return SweepAngle(dev, 1, int(f[5]), int(f[0]), acode & 1, st.light_tc(int(f[2]) & 0xFFFFFFFF),
                              angle, length_ticks)
        if typ == "B":
            st = self._dev(dev)
            angle = float(f[4])
            if not math.isfinite(angle):
                raise ValueError("non-finite angle")
            return SweepAngle(dev, 2, int(f[0]), int(f[1]), int(f[3]), st.light_tc(int(f[2]) & 0xFFFFFFFF), angle)
        if typ == "BUTTON":
            action = _BUTTON_ACTIONS.get(int(f[0]))
            if action is None:
                return RecordLine(dev, t, typ, tuple(f))
            st = self._dev(dev)
            return ButtonEvent(dev, max(st.imu_tc.last, 0), int(f[1]), action)
        if typ == "IMU_SCALES":
            st = self._dev(dev)
            gyro_mode, acc_mode = int(f[0]), int(f[1])
            st.scaler.set_modes(gyro_mode, acc_mode)
            return ImuScaleModes(dev, gyro_mode, acc_mode)
        if typ == "DISCONNECT":
            st = self._dev(dev)
            return Disconnect(dev, max(st.imu_tc.last, 0))
        if typ in _POSE_TYPES or typ == "LH_POSE":
            v = [float(x) for x in f[:7]]
            lh_id = int(f[7]) & 0xFFFFFFFF if typ == "LH_POSE" and len(f) > 7 else -1
            return RecordedPose(dev, t, (v[0], v[1], v[2]), (v[3], v[4], v[5], v[6]), typ, lh_id)
        return RecordLine(dev, t, typ, tuple(f))
