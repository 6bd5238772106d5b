"""One USB device's decoding state machine: ``RawFrame`` values in, typed events out.

A ``DeviceDecoder`` owns everything that is per device: the configuration assembler, the IMU
scaler, the timecode extenders (IMU and light), the light mode (raw0 = LH1 pulses, raw1 = LH2
sync/sweep words) and the button state.  Live devices and captures feed it the same frames.

Light mode: a wired device starts in raw0 and is switched by the host's feature report 0x04
(byte 1: 0 raw0, 1 raw1); an RF dongle by ``ff 87 06 01 <mode> ...``.  The decoder follows those
commands when it sees them (a capture holds the host's side too) and otherwise infers the mode
from the data (report 0x28 is raw1, 0x25 raw0).  RF packets use the v2 framing in raw1 mode, and
in raw0 mode for devices that are neither trackers nor wands (Knuckles).

Nothing malformed raises: a bad report is skipped and reported through ``on_warning`` (by default
``warnings.warn``) as a ``MalformedReportWarning`` naming the device, report id and capture offset;
``counters`` keeps the tallies.
"""

from __future__ import annotations

import struct
import warnings
from collections import Counter
from collections.abc import Callable

from decoder import buttons as btn
from decoder import wired
from decoder.config import ConfigAssembler, DeviceConfig
from decoder.devices import DeviceClass, EndpointRole
from decoder.errors import ConfigError, MalformedReportWarning, UnknownReportWarning
from decoder.gen_detect import LH1, LH2, UNKNOWN, GenerationDetector
from decoder.events import (
    Battery, DeviceConfigEvent, DeviceInfo, Disconnect, ImuSample, ImuScaleModes, InputState,
    Lh2LfsrWord, Lh2Sweep, Lh2Sync, LightPulse,
)
from decoder.frames import Direction, RawFrame, TransferType
from decoder.imu import ImuScaler
from decoder.raw0 import Raw0Error, parse_raw0
from decoder.raw1 import SWEEP, Raw1Error, parse_raw1
from decoder.timecode import TimecodeExtender
from decoder.watchman import (
    RfBattery, RfImu, RfInput, RfLight, WatchmanError, packet_payload, parse_v1, parse_v2, split_report,
)

RAW0 = 0
RAW1 = 1


def _subtype(config: DeviceConfig | None) -> str:
    """'tracker', 'wand', 'knuckles' or 'other' from the configuration's class and model."""
    if config is None:
        return "other"
    model = config.model.lower()
    cls = config.device_class.lower()
    if "knuckles" in model or "index" in model and "controller" in model:
        return "knuckles"
    if "tracker" in model or "tracker" in cls:
        return "tracker"
    if cls == "controller" or "controller" in model:
        return "wand"
    return "other"


class DeviceDecoder:
    """Decodes the frames of one USB device named ``name`` (e.g. ``T20``, ``WM0``)."""

    def __init__(self, name: str, cls: DeviceClass,
                 on_warning: Callable[[MalformedReportWarning], None] | None = None) -> None:
        self.name = name
        self.cls = cls
        self.config: DeviceConfig | None = None
        self.counters: Counter[str] = Counter()
        self.on_warning = on_warning or (lambda w: warnings.warn(w, stacklevel=4))
        self._assembler = ConfigAssembler()
        self._scaler = ImuScaler(is_hmd=cls.is_hmd)
        self._imu_ext = TimecodeExtender()
        self._light_ext = TimecodeExtender()
        self._last_imu32 = 0
        self._imu_seq_seen = False  # an IMU time is known (the reference for 24-bit light times)
        self._last_light32 = -1
        self._imu_seq = 0  # libsurvive starts its sequence filter at 0
        self._hw_to_sensor: dict[int, int] = {}
        self._mode = RAW0
        self._mode_from_host = False
        self._subtype = "other"
        self._buttons = btn.ButtonTracker()
        self._wired_map = btn.WIRED_WAND if cls.prefix == "WW" else btn.WIRED_TRACKER
        self._roles = cls.endpoints
        self._gen = GenerationDetector()
        self._gone = False  # a transfer failed with "device gone"; the next good one revives it

    # -- helpers -------------------------------------------------------------------------------
    def _warn(self, rid: int, reason: str, frame: RawFrame, unknown: bool = False) -> None:
        self.counters["malformed" if not unknown else "unknown_report"] += 1
        cls = UnknownReportWarning if unknown else MalformedReportWarning
        self.on_warning(cls(self.name, rid, reason, frame.offset))

    @property
    def light_mode(self) -> str:
        return "raw1" if self._mode == RAW1 else "raw0"

    @property
    def last_timecode(self) -> int:
        return max(self._imu_ext.last, self._light_ext.last, 0)

    def _set_config(self, cfg: DeviceConfig) -> DeviceConfigEvent:
        self.config = cfg
        self._scaler.set_config(cfg)
        self._hw_to_sensor = cfg.hw_to_sensor()
        self._subtype = _subtype(cfg)
        if self.cls.prefix == "T2" and self._subtype == "knuckles":
            self._wired_map = btn.RF_KNUCKLES
        return DeviceConfigEvent(self.name, cfg)

    # -- entry point -----------------------------------------------------------------------------
    def feed(self, frame: RawFrame) -> list:
        """Decode one frame; returns the events it holds (often none)."""
        data = frame.data
        if frame.status < 0:
            if self._gone:
                return []
            self._gone = True
            return [Disconnect(self.name, self.last_timecode)]
        if frame.transfer == TransferType.INTERRUPT:
            if frame.direction != Direction.IN:
                return []
            if not data:
                return []
            self._gone = False
            if self.config is None:
                self.counters["before_config"] += 1
                return []
            role = self._roles.get(frame.endpoint)
            try:
                if role is EndpointRole.IMU:
                    return self._imu_report(frame)
                if role is EndpointRole.LIGHT:
                    return self._light_report(frame)
                if role is EndpointRole.RF:
                    return self._rf_report(frame)
                if role is EndpointRole.BUTTONS:
                    return self._button_report(frame)
                if role is EndpointRole.MAINBOARD:
                    return []
            except (IndexError, ValueError, struct.error) as exc:
                self._warn(data[0], f"cannot parse ({exc})", frame)
                return []
            self._warn(data[0], f"data on unexpected endpoint {frame.endpoint}", frame, unknown=True)
            return []
        if frame.transfer == TransferType.CONTROL:
            return self._control(frame)
        return []

    # -- control transfers ------------------------------------------------------------------------
    def _control(self, frame: RawFrame) -> list:
        setup = frame.setup or b""
        data = frame.data
        if len(setup) < 4 or setup[3] != 0x03:  # only HID feature reports (wValue high byte 3)
            return []
        if frame.direction == Direction.OUT:
            if len(data) >= 2 and data[0] == 0x04 and not self.cls.is_rf:
                self._switch_mode(RAW1 if data[1] == 1 else RAW0, host=True)
            elif len(data) >= 5 and data[0] == 0xFF and data[1] == 0x87 and data[2] == 0x06:
                self._switch_mode(RAW1 if data[4] == 1 else RAW0, host=True)
            return []
        if not data:
            return []
        rid = data[0]
        if rid in (0x10, 0x11):
            try:
                cfg = self._assembler.feed(data)
            except ConfigError as exc:
                self.counters["bad_config"] += 1
                self.on_warning(MalformedReportWarning(self.name, rid, f"configuration: {exc}", frame.offset))
                self._assembler.reset()
                return []
            return [self._set_config(cfg)] if cfg is not None else []
        if rid == 0x01 and len(data) >= 3:
            self._scaler.set_modes(data[1], data[2])
            return [ImuScaleModes(self.name, data[1], data[2])]
        if rid in (0x05, 0x13) and len(data) >= 45:
            return [_version_info(self.name, data)]
        return []

    def _switch_mode(self, mode: int, host: bool) -> None:
        if mode != self._mode:
            self.counters["mode_switches"] += 1
        if mode == RAW1:
            self._decide(LH2)
        self._mode = mode
        self._mode_from_host = self._mode_from_host or host

    # -- IMU ------------------------------------------------------------------------------------
    def _imu_report(self, frame: RawFrame) -> list:
        data = frame.data
        if data[0] != 0x20:
            self._warn(data[0], "unknown report on the IMU endpoint", frame, unknown=True)
            return []
        if len(data) < wired.IMU_REPORT_LEN:
            self._warn(0x20, f"IMU report of {len(data)} bytes (needs 52)", frame)
            return []
        out = []
        name = self.name
        scale = self._scaler
        for raw, tc, seq in wired.imu_samples(data):
            d = (seq - self._imu_seq) & 0xFF
            if d == 0 or d >= 128:  # (int8)(seq - last) <= 0: a repeat of an older sample
                continue
            self._imu_seq = seq
            self._last_imu32 = tc
            self._imu_seq_seen = True
            acc, gyro = scale(raw)
            out.append(ImuSample(name, self._imu_ext(tc), acc, gyro, raw, seq))
        self.counters["imu"] += len(out)
        return out

    # -- wired light ------------------------------------------------------------------------------
    def _light_report(self, frame: RawFrame) -> list:
        data = frame.data
        rid = data[0]
        if rid == 0x25 or rid == 0x21:
            if rid == 0x25 and len(data) < 64 or rid == 0x21 and len(data) < 57:
                self._warn(rid, f"lightcap report of {len(data)} bytes", frame)
                return []
            if not self._mode_from_host:
                self._mode = RAW0
            if rid == 0x25:
                return self._pulses(wired.lightcap_0x25(data))
            return self._pulses(wired.lightcap_0x21(data), switchable=False)
        if rid == 0x28:
            if len(data) < 2 or data[1] > len(data) - 2:
                self._warn(rid, "raw1 report length byte exceeds the report", frame)
                return []
            if not self._mode_from_host:
                self._mode = RAW1
            return self._raw1(data[2:2 + data[1]], frame)
        if rid == 0x27:
            if len(data) < 14:
                self._warn(rid, "LFSR report too short", frame)
                return []
            if self.config is None:
                self.counters["light_before_config"] += 1
                return []
            hw = self._hw_to_sensor
            ext = self._light_ext
            return [Lh2LfsrWord(self.name, ext(t), hw.get(s, -1), s, flag, d, m)
                    for s, flag, t, d, m in wired.lfsr_0x27(data)]
        self._warn(rid, "unknown report on the light endpoint", frame, unknown=True)
        return []

    @property
    def generation(self) -> int:
        """1 or 2 once the base-station generation is known from the light, else -1."""
        return self._gen.generation

    def _decide(self, gen: int) -> None:
        if self._gen.generation == UNKNOWN:
            self._gen.decide(gen)

    def _pulses(self, pulses: list[tuple[int, int, int]], switchable: bool = True) -> list:
        """raw0 pulses as events.  As in libsurvive, the pulses seen while the base-station
        generation is being detected are not emitted (counted as ``pulses_during_gen_detect``),
        and once LH2 is known the raw0 pulses of devices that can switch to raw1 (``switchable``:
        HMD/2018-tracker report 0x25, RF raw0) are dropped (``raw0_pulses_dropped_lh2``): they are
        LH2 sweeps seen in the wrong mode.  LH1-only hardware (report 0x21) keeps its pulses."""
        name = self.name
        hw = self._hw_to_sensor
        ext = self._light_ext
        out = [LightPulse(name, ext(st), hw.get(s, -1), s, ln) for s, st, ln in pulses]
        gen = self._gen
        if gen.generation == UNKNOWN:
            for p in out:
                gen.push(p.timecode, p.length)
            self.counters["pulses_during_gen_detect"] += len(out)
            return []
        if gen.generation == LH2 and switchable:
            self.counters["raw0_pulses_dropped_lh2"] += len(out)
            return []
        self.counters["pulse"] += len(out)
        return out

    def _raw1(self, block: bytes, frame: RawFrame) -> list:
        self._decide(LH2)
        try:
            items, _ = parse_raw1(block)
        except Raw1Error as exc:
            items = exc.args[1]
            self._warn(frame.data[0], str(exc.args[0]), frame)
        if self.config is None:
            self.counters["light_before_config"] += len(items)
            return []
        name = self.name
        hw = self._hw_to_sensor
        ext = self._light_ext
        if not items:
            return []
        ref = self._last_imu32 if self._imu_seq_seen else self._last_light32
        times = ext.extend24_many([it[2] for it in items], ref)
        self._last_light32 = times[-1] & 0xFFFFFFFF
        out = [Lh2Sweep(name, t, ch, hw.get(a, -1), a, b) if kind == SWEEP else Lh2Sync(name, t, ch, a, b)
               for t, (kind, ch, _, a, b) in zip(times, items)]
        self.counters["lh2"] += len(out)
        return out

    # -- buttons ------------------------------------------------------------------------------
    def _button_report(self, frame: RawFrame) -> list:
        data = frame.data
        if data[0] != 0x01:
            self._warn(data[0], "unknown report on the buttons endpoint", frame, unknown=True)
            return []
        if len(data) < 3:
            self._warn(1, "button report too short", frame)
            return []
        typ = wired.button_report_type(data)
        tc = self.last_timecode
        if typ == 0x0100:
            if len(data) < 0x1C:
                self._warn(1, "button input report too short", frame)
                return []
            bits, trigger, px, py = wired.button_input(data)
            b, t = btn.map_bits(bits, self._wired_map)
            out: list = self._buttons.update(self.name, tc, b, t)
            out.append(InputState(self.name, tc, b, t, trigger, px, py))
            return out
        if typ == 0x0400 and len(data) > 14:
            return [Battery(self.name, tc, data[14] & 0x7F, bool(data[14] & 0x80))]
        return []

    # -- RF -------------------------------------------------------------------------------------
    def _rf_report(self, frame: RawFrame) -> list:
        data = frame.data
        rid = data[0]
        if rid == 0x26:
            return [Disconnect(self.name, self.last_timecode)]
        if rid not in (0x23, 0x24):
            self._warn(rid, "unknown RF report", frame, unknown=True)
            return []
        try:
            packets = split_report(data)
        except WatchmanError as exc:
            self._warn(rid, str(exc), frame)
            return []
        out: list = []
        v2 = self._mode == RAW1 or self._subtype not in ("tracker", "wand")
        for pkt in packets:
            try:
                time16, payload = packet_payload(pkt)
            except WatchmanError as exc:
                self._warn(rid, str(exc), frame)
                continue
            try:
                items = parse_v2(time16, payload) if v2 else parse_v1(time16, payload)
            except WatchmanError as exc:
                self._warn(rid, f"watchman payload: {exc}", frame)
                items = exc.items
            for it in items:
                self._rf_item(it, out, frame)
        return out

    def _rf_item(self, it, out: list, frame: RawFrame) -> None:
        if type(it) is RfLight:
            if self.config is None:
                self.counters["light_before_config"] += 1
                return
            if self._mode == RAW1:
                out.extend(self._raw1(it.block, frame))
                return
            try:
                pulses = parse_raw0(it.block, it.time16 >> 8, self._last_imu32)
            except Raw0Error as exc:
                self._warn(frame.data[0], f"raw0 light: {exc}", frame)
                return
            out.extend(self._pulses(pulses))
        elif type(it) is RfImu:
            self._last_imu32 = it.time32
            self._imu_seq_seen = True
            acc, gyro = self._scaler(it.raw)
            out.append(ImuSample(self.name, self._imu_ext(it.time32), acc, gyro, it.raw))
            self.counters["imu"] += 1
        elif type(it) is RfInput:
            tc = self.last_timecode
            touches = None
            if it.touch is not None:
                touches = 0
                for bit, bid in btn.KNUCKLES_TOUCH.items():
                    if it.touch >> bit & 1:
                        touches |= 1 << bid
            buttons = None
            if it.buttons is not None:
                mapping = btn.RF_KNUCKLES if self._subtype == "knuckles" else btn.RF_WAND
                buttons, pad_touch = btn.map_bits(it.buttons, mapping)
                if touches is None:
                    touches = pad_touch
            out.extend(self._buttons.update(self.name, tc, buttons, touches))
            out.append(InputState(
                self.name, tc, self._buttons.buttons, self._buttons.touches, it.trigger,
                it.pad[0] if it.pad else None, it.pad[1] if it.pad else None, it.fingers, it.grip_force,
                it.pad_force))
        elif type(it) is RfBattery:
            out.append(Battery(self.name, self.last_timecode, it.percent, it.charging))


def _version_info(name: str, data: bytes) -> DeviceInfo:
    revision, board = struct.unpack_from("<II", data, 1)
    fw_name = bytes(b & 0x7F for b in data[9:9 + 32]).split(b"\x00", 1)[0].decode("ascii", "replace")
    hw_id = struct.unpack_from("<I", data, 41)[0] if len(data) >= 45 else 0
    fpga = ""
    if len(data) >= 53:
        major, minor, patch = struct.unpack_from("<HBB", data, 49)
        fpga = f"{major}.{minor}.{patch}"
    return DeviceInfo(name, revision, board, fw_name, hw_id, fpga)
