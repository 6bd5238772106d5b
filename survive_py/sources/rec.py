"""libsurvive recordings (``.rec`` / ``.rec.gz``, section 4 of the protocol reference), streamed
into the decoder's typed events.

A recording already holds decoded records, so it enters the pipeline after the USB layer: raw
IMU counts (``i``; ``I`` only where a device has no ``i`` lines), raw LH1 pulses (``C``), LH2 syncs
and sweeps (``Y``, ``W``), angles (``A``, ``B``), buttons, IMU scale modes, configurations,
disconnects; libsurvive's own results come as ``RecordedPose`` (``POSE``, ``EXTERNAL_POSE``,
``LH_POSE``), ``RecordedVelocity`` and ``RecordedLh1Sweep`` (``L``/``R``), everything else as
``RecordLine``.  Both the old and the new line variants are read (IMU lines with or without
magnetometer fields, ``LH_POSE`` with or without an id), and run times in ``%0.6f`` or C hex floats.

The frequent numeric lines are parsed by a compiled kernel (``survive_py.sources.rec_kernels``)
into event columns; the rare ones by Python, in order.  A line the kernel's rules reject is
skipped with a ``RecLineWarning``.  The 32-bit timecodes of the file are extended to 64 bits per
device and stream (IMU, light), the same way the USB decoder extends the wire's.
"""

from __future__ import annotations

import os
import warnings
from collections import deque
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np

from decoder.columns import EventColumns, in_order
from decoder.config import DeviceConfig, parse_config
from decoder.errors import ConfigError
from decoder.events import ButtonEvent, DeviceConfigEvent, Disconnect, ImuScaleModes
from decoder.imu import ImuScaler
from decoder.timecode import TICKS_PER_SECOND, TimecodeExtender
from survive_py.sources import rec_kernels as RK
from survive_py.sources.byte_stream import iter_chunks
from survive_py.sources.errors import CaptureWarning, NotACaptureError
from survive_py.sources.prefetch import prefetch


class RecordedPose(NamedTuple):
    """A pose libsurvive wrote (``POSE``: a device's head frame in its world, floor offset removed;
    ``LH_POSE``: base station ``device`` = its index, ``lighthouse_id`` its OOTX id or -1;
    ``EXTERNAL_POSE``: an external system's pose).  Position in metres, quaternion w-first."""

    device: str
    time_s: float
    position_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    what: str  # "POSE", "LH_POSE" or "EXTERNAL_POSE"
    lighthouse_id: int = -1
    kind = "recorded_pose"


class RecordedVelocity(NamedTuple):
    """A velocity libsurvive wrote (``VELOCITY`` / ``EXTERNAL_VELOCITY``): linear in m/s, angular as
    an axis-angle rate in rad/s, in its world frame."""

    device: str
    time_s: float
    linear_m_s: tuple[float, float, float]
    angular_rad_s: tuple[float, float, float]
    what: str
    kind = "recorded_velocity"


class RecordedLh1Sweep(NamedTuple):
    """libsurvive's disambiguated LH1 record (``L``/``R`` lines): ``side`` L or R (from the acode),
    ``axis`` 0 = X, 1 = Y, ``sensor`` (< 0: -1 sync of the sweeping station, -2 the other, -3 end
    of sweep), ``time_in_sweep`` ticks, ``timecode`` 64-bit ticks, ``length`` ticks, ``lighthouse``."""

    device: str
    timecode: int
    side: str
    axis: int
    sensor: int
    acode: int
    time_in_sweep: int
    length: int
    lighthouse: int
    kind = "recorded_lh1"


class RecordLine(NamedTuple):
    """Any other line, split into fields (``time_s``, device or tag, line type, the rest)."""

    device: str
    time_s: float
    type: str
    fields: tuple[str, ...]
    kind = "record"


RECORDING_EVENT_KINDS: dict[str, type] = {c.kind: c for c in (RecordedPose, RecordedVelocity, RecordedLh1Sweep,
                                                                 RecordLine)}
"""The kinds only a libsurvive recording gives (besides ``decoder.events.EVENT_KINDS``)."""


class RecLineWarning(CaptureWarning):
    """A line of a recording that could not be parsed (skipped)."""


_BUTTON_ACTIONS = {3: "down", 2: "up", 5: "touch", 4: "untouch"}
_FAST_TYPES = frozenset({"i", "I", "C", "W", "Y", "A", "B", "L", "R", "POSE", "EXTERNAL_POSE", "VELOCITY",
                         "EXTERNAL_VELOCITY"})
_STATE_TYPES = frozenset({"CONFIG", "IMU_SCALES"})
_TIMED_BY_IMU = frozenset({"BUTTON", "DISCONNECT"})  # events stamped with the device's last IMU time
# what the fast line types become: a category per type code, and for light lines the field that
# holds the 32-bit timecode
_CAT_OTHER, _CAT_IMU, _CAT_LIGHT, _CAT_POSE, _CAT_VELOCITY, _CAT_LH1 = range(6)
_N_CATEGORIES = 6
_CATEGORY = np.zeros(256, np.intp)
_TC_FIELD = np.zeros(256, np.intp)
for _codes, _cat in (((RK.T_IMU_RAW, RK.T_IMU_CAL), _CAT_IMU),
                     ((RK.T_PULSE, RK.T_SWEEP, RK.T_SYNC, RK.T_ANGLE1, RK.T_ANGLE2), _CAT_LIGHT),
                     ((RK.T_POSE, RK.T_EXT_POSE), _CAT_POSE), ((RK.T_VEL, RK.T_EXT_VEL), _CAT_VELOCITY),
                     ((RK.T_LH1_L, RK.T_LH1_R), _CAT_LH1)):
    _CATEGORY[list(_codes)] = _cat
for _code, _fld in ((RK.T_PULSE, 1), (RK.T_SWEEP, 2), (RK.T_SYNC, 1), (RK.T_ANGLE1, 2), (RK.T_ANGLE2, 2)):
    _TC_FIELD[_code] = _fld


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
    __slots__ = ("imu_tc", "light_tc", "lh1_tc", "scaler", "hw_to_sensor", "sensor_to_hw", "seen_raw_imu",
                 "config")

    def __init__(self, name: str) -> None:
        self.imu_tc = TimecodeExtender()
        self.light_tc = TimecodeExtender()
        self.lh1_tc = TimecodeExtender()
        self.scaler = ImuScaler(is_hmd=name.startswith("HMD"))
        self.hw_to_sensor = np.arange(256, dtype=np.int16)  # identity until a configuration maps it
        self.sensor_to_hw = np.arange(256, dtype=np.int16)
        self.seen_raw_imu = False
        self.config: DeviceConfig | None = None

    def set_config(self, cfg: DeviceConfig) -> None:
        self.config = cfg
        self.scaler.set_config(cfg)
        self.hw_to_sensor = np.arange(256, dtype=np.int16)
        self.sensor_to_hw = np.arange(256, dtype=np.int16)
        for hw, i in cfg.hw_to_sensor().items():
            if 0 <= hw < 256 and 0 <= i < 256:
                self.hw_to_sensor[hw] = i
                self.sensor_to_hw[i] = hw


class RecordingReader:
    """A libsurvive recording.  Iterate it for events, or use ``batches()`` for columns.

    ``lines`` counts the lines read, ``bad_lines`` those skipped with a ``RecLineWarning``,
    ``configs`` maps device names to their ``DeviceConfig``, ``first_time_s`` / ``last_time_s`` are
    the run times of the first and last lines.  A truncated or corrupt gzip stream raises after
    every complete line before it was delivered.
    """

    def __init__(self, path: str | os.PathLike[str], threads: bool = True) -> None:
        self.path = os.fspath(path)
        self.threads = threads
        # True: a device's recorded angle lines (A/B) are not made into columns in a block where the
        # device also has raw light lines (C/W); the pipeline decodes its own angles from those
        self.angles_from_raw_light = False
        self.lines = 0
        self.bad_lines = 0
        self.first_time_s: float | None = None
        self.last_time_s: float | None = None
        self.configs: dict[str, DeviceConfig] = {}
        self._devs: dict[str, _DeviceState] = {}
        self._names: dict[int, str] = {}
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
        for cols, objs in self.batches():
            yield from in_order(cols, objs)

    def batches(self) -> Iterator[tuple[list[EventColumns], list[tuple[int, object]]]]:
        """The recording in stretches: event columns plus ``(order key, event)`` objects, where
        the order key is ``line number << 8``.  Inflating and the compiled line parser run one
        block ahead in a background thread (``prefetch``); with ``threads=False`` in this one."""
        line0 = 0
        free: deque[RK.LineBuffers] = deque()  # parser outputs the consumer is done with
        blocks = prefetch(lambda: self._parsed_blocks(free)) if self.threads else self._parsed_blocks(free)
        for data, offset, size, parsed, lines in blocks:
            out, n = self._block(data, parsed, line0, offset)  # copies all it keeps out of ``lines``
            free.append(lines)
            line0 += n
            self.bytes_read = offset + size
            yield out

    def _parsed_blocks(self, free: deque) -> Iterator[tuple[bytes, int, int, tuple, RK.LineBuffers]]:
        """Blocks of whole lines: the bytes, their stream offset, how many of the file's bytes they
        hold, the parser's rows and the ``LineBuffers`` holding them (taken from ``free``, where
        the consumer returns them: at most the blocks in flight are ever allocated)."""
        rest = b""
        offset = 0  # stream offset of rest[0]
        checked = False
        for chunk in iter_chunks(self.path, chunk_size=1 << 18, first_chunk_size=1 << 16):
            data = rest + chunk
            if not checked:
                checked = True
                if not looks_like_rec(data[:256]):
                    raise NotACaptureError(self.path, 0, "not a libsurvive recording (no run time at line start)")
            cut = data.rfind(b"\n") + 1
            if cut == 0:
                rest = data
                continue
            lines = free.popleft() if free else RK.LineBuffers()
            yield data, offset, cut, lines.parse(np.frombuffer(data, np.uint8), cut), lines
            offset += cut
            rest = data[cut:]
        if not checked:
            raise NotACaptureError(self.path, 0, "empty file")
        if rest.strip():  # a last line without newline at a clean end of file
            data = rest + b"\n"
            lines = free.popleft() if free else RK.LineBuffers()
            yield data, offset, len(rest), lines.parse(np.frombuffer(data, np.uint8), len(data)), lines

    # -- one block of whole lines ----------------------------------------------------------------------
    def _block(self, data: bytes, parsed: tuple, line0: int, offset: int):
        start, stop, code, dev, tim, nfl, f = parsed
        n = len(start)
        self.lines += n
        cols: list[EventColumns] = []
        objs: list[tuple[int, object]] = []
        fast = code != RK.T_OTHER
        raw_light: set[int] = set()
        if self.angles_from_raw_light:
            raw_light = set(RK.devices_with(code, dev, RK.T_PULSE, RK.T_SWEEP).tolist())
        # state-changing lines split the block into segments
        others = np.nonzero(~fast)[0].tolist()
        kinds = {}
        for i in others:
            parts = data[start[i]:stop[i]].split(maxsplit=3)
            kinds[i] = parts[2].decode("ascii", "replace") if len(parts) >= 3 else ""
        cuts = [i for i in others if kinds[i] in _STATE_TYPES] + [n]
        seg_a = 0
        oi = 0
        for c in cuts:
            seg_b = c
            imu_lines, imu_tcs = self._fast_segment(seg_a, seg_b, code, dev, tim, nfl, f, line0, cols,
                                                     data, start, stop, raw_light)
            while oi < len(others) and others[oi] <= min(c, n - 1):
                i = others[oi]
                oi += 1
                last_imu = self._imu_before(imu_lines, imu_tcs, line0 + i) if kinds[i] in _TIMED_BY_IMU else {}
                for j, ev in enumerate(self._line(data[start[i]:stop[i]], offset + int(start[i]), last_imu,
                                                  kinds[i] in _FAST_TYPES)):
                    objs.append((((line0 + i) << 8) + j, ev))
            seg_a = c + 1
        if n:  # run times of the first and the last line
            if self.first_time_s is None:
                self.first_time_s = self._line_time(data, start, stop, fast, tim, 0)
            t_last = self._line_time(data, start, stop, fast, tim, n - 1)
            if t_last is not None:
                self.last_time_s = t_last
        return (cols, objs), n

    @staticmethod
    def _line_time(data, start, stop, fast, tim, i) -> float | None:
        if fast[i]:
            return float(tim[i])
        try:
            return _time(data[start[i]:stop[i]].split(maxsplit=1)[0].decode("ascii"))
        except (ValueError, IndexError, UnicodeDecodeError):
            return None

    @staticmethod
    def _imu_before(imu_lines: dict, imu_tcs: dict, line: int) -> dict:
        """Per device with IMU lines in the current segment, the last 64-bit IMU time before
        ``line`` (``imu_tcs[name][0]`` is the time before the segment)."""
        out = {}
        for name, ls in imu_lines.items():
            k = int(np.searchsorted(ls, line))
            out[name] = max(int(imu_tcs[name][k]), 0)
        return out

    def _fast_segment(self, a: int, b: int, code, dev, tim, nfl, f, line0: int, cols: list,
                      data: bytes, start, stop, raw_light: set[int]) -> tuple[dict, dict]:
        """Lines ``a..b-1`` of the block (no state-changing line among them) into event columns,
        grouped by device and kind in one compiled pass (``group_rows``), each in line order."""
        imu_lines: dict[str, np.ndarray] = {}
        imu_tcs: dict[str, np.ndarray] = {}
        if b <= a:
            return imu_lines, imu_tcs
        hashes, offsets, rows = RK.group_rows(code, dev, a, b, _CATEGORY, _N_CATEGORIES)
        for j, h in enumerate(hashes.tolist()):
            bounds = offsets[j * _N_CATEGORIES:(j + 1) * _N_CATEGORIES + 1].tolist()  # this device's groups
            name = self._names.get(h)
            if name is None:
                i = int(rows[bounds[0]])  # a line of this device (any gives its name)
                name = self._names[h] = data[start[i]:stop[i]].split()[1].decode("utf-8", "replace")
            st = self._dev(name)
            by_cat = [rows[bounds[k]:bounds[k + 1]] for k in range(_N_CATEGORIES)]  # its lines, per category
            # -- IMU: i lines, and I lines only where the device has no i lines (yet)
            r = by_cat[_CAT_IMU]
            if len(r):
                is_raw = code[r] == RK.T_IMU_RAW
                if st.seen_raw_imu:
                    keep = is_raw
                elif is_raw.any():
                    keep = is_raw | (np.arange(len(r)) < int(np.argmax(is_raw)))
                    st.seen_raw_imu = True
                else:
                    keep = None
                if keep is not None and not keep.all():
                    r, is_raw = r[keep], is_raw[keep]
                lines = line0 + r
                g = f[r]  # the rows' fields, gathered once
                prev = st.imu_tc.last
                tc = st.imu_tc.extend_many(g[:, 1].astype(np.int64))
                if is_raw.all():
                    raw = np.rint(g[:, 2:8]).astype(np.int16)
                    acc, gyro = st.scaler.scale_arrays(raw)
                else:
                    raw = np.where(is_raw[:, None], np.rint(g[:, 2:8]), 0).astype(np.int16)
                    acc, gyro = st.scaler.scale_arrays(raw)
                    acc = np.where(is_raw[:, None], acc, g[:, 2:5])
                    gyro = np.where(is_raw[:, None], gyro, g[:, 5:8])
                nf = nfl[r]
                seq = np.where(nf == 12, g[:, 11], np.where(nf == 9, g[:, 8], -1)).astype(np.int16)
                cols.append(EventColumns("imu", name, lines << 8, {
                    "timecode": tc, "accel_g": acc, "gyro_rad_s": gyro, "raw": raw, "seq": seq}))
                imu_lines[name] = lines
                imu_tcs[name] = np.concatenate([[prev], tc])
            # -- light: one 64-bit extender over C, W, Y, A and B lines in order
            r = by_cat[_CAT_LIGHT]
            if len(r):
                cc = code[r]
                tc = st.light_tc.extend_many(f.ravel()[r * RK.NF + _TC_FIELD[cc]].astype(np.int64))
                self._light_columns(name, st, cc, r, f, tc, (line0 + r) << 8, cols, h in raw_light)
            # -- libsurvive's own results
            r = by_cat[_CAT_POSE]
            if len(r):
                cols.append(EventColumns("recorded_pose", name, (line0 + r) << 8, {
                    "time_s": tim[r], "position_m": f[r, 0:3], "quat_wxyz": f[r, 3:7],
                    "what": np.where(code[r] == RK.T_POSE, "POSE", "EXTERNAL_POSE"),
                    "lighthouse_id": np.full(len(r), -1)}, RecordedPose))
            r = by_cat[_CAT_VELOCITY]
            if len(r):
                cols.append(EventColumns("recorded_velocity", name, (line0 + r) << 8, {
                    "time_s": tim[r], "linear_m_s": f[r, 0:3], "angular_rad_s": f[r, 3:6],
                    "what": np.where(code[r] == RK.T_VEL, "VELOCITY", "EXTERNAL_VELOCITY")}, RecordedVelocity))
            r = by_cat[_CAT_LH1]
            if len(r):
                cols.append(EventColumns("recorded_lh1", name, (line0 + r) << 8, {
                    "timecode": st.lh1_tc.extend_many(f[r, 4].astype(np.int64)),
                    "side": np.where(code[r] == RK.T_LH1_L, "L", "R"), "axis": f[r, 0].astype(np.int16),
                    "sensor": f[r, 1].astype(np.int16), "acode": f[r, 2].astype(np.int16),
                    "time_in_sweep": f[r, 3].astype(np.int64), "length": f[r, 5].astype(np.int64),
                    "lighthouse": f[r, 6].astype(np.int16)}, RecordedLh1Sweep))
        return imu_lines, imu_tcs

    @staticmethod
    def _light_columns(name, st, cc, r, f, tc, order, cols, skip_angles: bool = False) -> None:
        """Pulse, sweep, sync and (unless ``skip_angles``) angle columns of one device's light
        lines ``r`` (type codes ``cc``)."""
        present = np.bincount(cc, minlength=RK.T_ANGLE2 + 1)
        kinds = (RK.T_PULSE, RK.T_SWEEP, RK.T_SYNC) + (() if skip_angles else (RK.T_ANGLE1, RK.T_ANGLE2))
        for code in kinds:
            if not present[code]:
                continue
            m = cc == code if present[code] < len(cc) else slice(None)
            g = f[r[m]]  # the rows' fields, gathered once
            t, o = tc[m], order[m]
            if code == RK.T_PULSE:
                hw = g[:, 0].astype(np.int16)
                cols.append(EventColumns("pulse", name, o, {
                    "timecode": t, "sensor": st.hw_to_sensor[hw & 0xFF], "hw_sensor": hw,
                    "length": g[:, 2].astype(np.int32)}))
            elif code == RK.T_SWEEP:
                sensor = g[:, 1].astype(np.int16)
                cols.append(EventColumns("sweep", name, o, {
                    "timecode": t, "channel": g[:, 0].astype(np.int16), "sensor": sensor,
                    "hw_sensor": st.sensor_to_hw[sensor & 0xFF], "half_clock": g[:, 3].astype(np.int16)}))
            elif code == RK.T_SYNC:
                cols.append(EventColumns("sync", name, o, {
                    "timecode": t, "channel": g[:, 0].astype(np.int16), "ootx": g[:, 2].astype(np.int16),
                    "gen": g[:, 3].astype(np.int16)}))
            elif code == RK.T_ANGLE1:
                cols.append(EventColumns("angle", name, o, {
                    "gen": np.full(len(g), 1, np.int16), "lighthouse": g[:, 5].astype(np.int16),
                    "sensor": g[:, 0].astype(np.int16), "axis": (g[:, 1].astype(np.int64) & 1).astype(np.int16),
                    "timecode": t, "angle": g[:, 4], "length": np.rint(g[:, 3] * TICKS_PER_SECOND).astype(np.int64)}))
            else:
                cols.append(EventColumns("angle", name, o, {
                    "gen": np.full(len(g), 2, np.int16), "lighthouse": g[:, 0].astype(np.int16),
                    "sensor": g[:, 1].astype(np.int16), "axis": g[:, 3].astype(np.int16), "timecode": t,
                    "angle": g[:, 4], "length": np.zeros(len(g), np.int64)}))

    # -- the rare lines, in Python --------------------------------------------------------------------
    def _bad(self, off: int, why: str) -> None:
        self.bad_lines += 1
        warnings.warn(RecLineWarning(f"{self.path}: line at byte {off} skipped: {why}"), stacklevel=3)

    def _line(self, raw: bytes, off: int, last_imu: dict[str, int], fast_type: bool) -> Iterator[object]:
        if b"\x00" in raw:
            raw = raw.replace(b"\x00", b"")
        text = raw.decode("utf-8", errors="replace")
        if not text.strip():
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
        dev, typ = parts[1], parts[2]
        rest = parts[3] if len(parts) > 3 else ""
        if fast_type:
            self._bad(off, f"{dev} {typ}: fields do not parse ({rest.strip()[:60]!r})")
            return
        if typ == "CONFIG":
            try:
                cfg = parse_config(rest)
            except ConfigError as exc:
                self._bad(off, f"{dev} CONFIG: {exc}")
                return
            self._dev(dev).set_config(cfg)
            self.configs[dev] = cfg
            yield DeviceConfigEvent(dev, cfg)
            return
        f = rest.split()
        try:
            ev = self._typed(dev, typ, f, t, last_imu)
        except (ValueError, IndexError) as exc:
            self._bad(off, f"{dev} {typ}: {exc}")
            return
        if ev is not None:
            yield ev

    def _typed(self, dev: str, typ: str, f: list[str], t: float, last_imu: dict[str, int]) -> object | None:
        if typ == "BUTTON":
            action = _BUTTON_ACTIONS.get(int(f[0]))
            if action is None:
                return RecordLine(dev, t, typ, tuple(f))
            return ButtonEvent(dev, self._last_imu(dev, last_imu), int(f[1]), action)
        if typ == "IMU_SCALES":
            gyro_mode, acc_mode = int(f[0]), int(f[1])
            self._dev(dev).scaler.set_modes(gyro_mode, acc_mode)
            return ImuScaleModes(dev, gyro_mode, acc_mode)
        if typ == "DISCONNECT":
            return Disconnect(dev, self._last_imu(dev, last_imu))
        if typ == "LH_POSE":
            v = [float(x) for x in f[:7]]
            lh_id = int(f[7]) & 0xFFFFFFFF if len(f) > 7 else -1
            return RecordedPose(dev, t, (v[0], v[1], v[2]), (v[3], v[4], v[5], v[6]), typ, lh_id)
        return RecordLine(dev, t, typ, tuple(f))

    def _last_imu(self, dev: str, last_imu: dict[str, int]) -> int:
        if dev in last_imu:
            return last_imu[dev]
        st = self._devs.get(dev)
        return max(st.imu_tc.last, 0) if st is not None else 0
