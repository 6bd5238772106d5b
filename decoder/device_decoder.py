"""One USB device's decoding state machine: raw frames in, typed events out.

A ``DeviceDecoder`` owns everything that is per device: the configuration assembler, the IMU
scaler, the timecode extenders (IMU and light), the light mode (raw0 = LH1 pulses, raw1 = LH2
sync/sweep words), the base-station generation detector and the button state.  Captures feed it
``FrameBatch`` runs (``feed_batch``), live devices single ``RawFrame`` values (``feed``); both go
through the same compiled kernels (``decoder.kernels_usb``).

Configuration, IMU range and light mode are learnt from the feature-report exchanges wherever they
come from: a capture's (or libusb's) control transfers with their setup packet, or a HID API's
``get/send feature report`` (a CONTROL ``RawFrame`` with ``setup=None``, its direction telling a GET
reply from a SET).

Light mode: a wired device starts in raw0 and is switched by the host's feature report 0x04
(byte 1: 0 raw0, 1 raw1); an RF dongle by ``ff 87 06 01 <mode> ...``.  The decoder follows those
commands when it sees them (a capture holds the host's side too) and otherwise infers the mode
from the data (report 0x28 is raw1, 0x25 raw0).  RF packets use the v2 framing in raw1 mode, and
in raw0 mode for devices that are neither trackers nor wands (Knuckles).

As in libsurvive: nothing of a device is decoded before its configuration has arrived
(``counters["before_config"]``); raw0 pulses seen while the base-station generation is being
detected are not emitted (``pulses_during_gen_detect``), and in an LH2 room the raw0 pulses of
devices that can switch to raw1 (report 0x25, RF) are dropped (``raw0_pulses_dropped_lh2``);
LH1-only hardware (report 0x21) keeps them.

Nothing malformed raises: a bad report is skipped and reported through ``on_warning`` (by default
``warnings.warn``) as a ``MalformedReportWarning`` naming the device, report id and capture offset;
``counters`` keeps the tallies.
"""

from __future__ import annotations

import struct
import warnings
from collections import Counter
from collections.abc import Callable

import numpy as np

from decoder import buttons as btn
from decoder import gen_detect
from decoder import kernels_usb as K
from decoder import wired
from decoder.columns import EventColumns, in_order
from decoder.config import ConfigAssembler, DeviceConfig
from decoder.devices import DeviceClass, EndpointRole
from decoder.errors import ConfigError, MalformedReportWarning, UnknownReportWarning
from decoder.events import (
    Battery, DeviceConfigEvent, DeviceInfo, Disconnect, HeadsetStatus, ImuScaleModes, InputState, Lh2LfsrWord,
)
from decoder.frames import Direction, FrameBatch, RawFrame, TransferType
from decoder.imu import ImuScaler

RAW0 = 0
RAW1 = 1
_ROLE_CODE = {EndpointRole.IMU: K.ROLE_IMU, EndpointRole.LIGHT: K.ROLE_LIGHT, EndpointRole.BUTTONS: K.ROLE_BUTTONS,
              EndpointRole.RF: K.ROLE_RF, EndpointRole.MAINBOARD: K.ROLE_MAINBOARD}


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
        self._state = K.new_state()
        self._hw_to_sensor = np.full(256, -1, np.int16)
        self._subtype = "other"
        self._buttons = btn.ButtonTracker()
        self._wired_map = btn.WIRED_WAND if cls.prefix == "WW" else btn.WIRED_TRACKER
        self._role_by_ep = np.zeros(128, np.int8)
        for ep, role in cls.endpoints.items():
            self._role_by_ep[ep] = _ROLE_CODE[role]
        self._gone = False  # a transfer failed with "device gone"; the next good one revives it
        self._events_clock = 0  # the latest timecode of the IMU and light events emitted so far

    # -- state ------------------------------------------------------------------------------------
    @property
    def light_mode(self) -> str:
        return "raw1" if self._state[K.S_MODE] == RAW1 else "raw0"

    @property
    def generation(self) -> int:
        """1 or 2 once the base-station generation is known from the light, else -1."""
        return int(self._state[K.S_GEN])

    @property
    def last_timecode(self) -> int:
        return int(max(self._state[K.S_IMU64], self._state[K.S_LIGHT64], 0))

    def _set_config(self, cfg: DeviceConfig) -> DeviceConfigEvent:
        self.config = cfg
        self._scaler.set_config(cfg)
        self._hw_to_sensor[:] = -1
        for hw, i in cfg.hw_to_sensor().items():
            if 0 <= hw < 256:
                self._hw_to_sensor[hw] = i
        self._subtype = _subtype(cfg)
        if self.cls.prefix == "T2" and self._subtype == "knuckles":
            self._wired_map = btn.RF_KNUCKLES
        return DeviceConfigEvent(self.name, cfg)

    def _switch_mode(self, mode: int, host: bool) -> None:
        st = self._state
        if mode != st[K.S_MODE]:
            self.counters["mode_switches"] += 1
        if mode == RAW1 and st[K.S_GEN] == gen_detect.UNKNOWN:
            st[K.S_GEN] = gen_detect.LH2
        st[K.S_MODE] = mode
        st[K.S_MODE_FROM_HOST] |= int(host)

    def _warn(self, rid: int, reason: str, offset: int, unknown: bool = False) -> None:
        self.counters["malformed" if not unknown else "unknown_report"] += 1
        cls = UnknownReportWarning if unknown else MalformedReportWarning
        self.on_warning(cls(self.name, rid, reason, offset))

    # -- entry points ------------------------------------------------------------------------------
    def feed(self, frame: RawFrame) -> list:
        """Decode one frame (a live device's report); returns its events as objects."""
        if frame.status >= 0 and frame.transfer == TransferType.INTERRUPT:
            if frame.direction != Direction.IN or not frame.data:
                return []
            cols, objs = self.feed_batch(FrameBatch.single(frame), np.zeros(1, np.int64), [])
            return in_order(cols, objs)
        _, objs = self.feed_batch(FrameBatch.empty(), np.zeros(0, np.int64), [(0, frame)])
        return [e for _, e in objs]

    def feed_batch(self, batch: FrameBatch, rows: np.ndarray, controls: list[tuple[int, RawFrame]]
                   ) -> tuple[list[EventColumns], list[tuple[int, object]]]:
        """Decode this device's interrupt frames ``rows`` (indices into ``batch``) and its
        control / failed frames ``controls`` ((capture index, frame), in order) of one batch.

        Returns event columns and ``(order key, event)`` objects; order keys are
        ``capture frame index << 8 | position``."""
        cols: list[EventColumns] = []
        objs: list[tuple[int, object]] = []
        if not controls:
            self._run(batch, rows, cols, objs)
            return cols, objs
        idx = batch.index[rows] if len(rows) else np.zeros(0, np.int64)
        start = 0
        for cap_index, frame in controls:
            stop = int(np.searchsorted(idx, cap_index))
            if stop > start:
                self._run(batch, rows[start:stop], cols, objs)
            start = stop
            for j, ev in enumerate(self._control_or_status(frame)):
                objs.append(((cap_index << 8) + j, ev))
        if start < len(rows):
            self._run(batch, rows[start:], cols, objs)
        return cols, objs

    # -- control transfers and failures -----------------------------------------------------------
    def _control_or_status(self, frame: RawFrame) -> list:
        if frame.status < 0:
            if self._gone:
                return []
            self._gone = True
            return [Disconnect(self.name, self.last_timecode)]
        if frame.transfer != TransferType.CONTROL:
            return []
        setup = frame.setup
        data = frame.data
        # a HID feature report: a usbmon/libusb control transfer with its setup packet (class request,
        # wValue high byte 3), or, without one, an exchange a HID API made (hidapi's get/send feature report)
        if setup is not None and (len(setup) < 4 or setup[3] != 0x03 or setup[0] & 0x60 != 0x20):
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

    # -- interrupt runs ----------------------------------------------------------------------------
    def _run(self, batch: FrameBatch, rows: np.ndarray, cols: list[EventColumns], objs: list) -> None:
        if not len(rows):
            return
        self._gone = False
        if self.config is None and self.cls.needs_config:
            self.counters["before_config"] += len(rows)
            return
        role = self._role_by_ep[batch.endpoint[rows] & 0x7F]
        buttons = np.nonzero(role == K.ROLE_BUTTONS)[0]
        if not len(buttons):
            self._run_reports(batch, rows, role, cols, objs)
            return
        # a wired button report takes the device clock where it lies: the reports before it are decoded
        # first, so that how the stream is cut into batches (file chunks, live polls) changes nothing
        start = 0
        for b in buttons.tolist():
            if b > start:
                self._run_reports(batch, rows[start:b], role[start:b], cols, objs)
            r = int(rows[b])
            key = int(batch.index[r]) << 8
            for j, ev in enumerate(self._button_report(batch.data_of(r), int(batch.offset[r]),
                                                       float(batch.host_time_s[r]), self.last_timecode)):
                objs.append((key + j, ev))
            start = b + 1
        if start < len(rows):
            self._run_reports(batch, rows[start:], role[start:], cols, objs)

    def _run_reports(self, batch: FrameBatch, rows: np.ndarray, role: np.ndarray, cols: list[EventColumns],
                     objs: list) -> None:
        """Decode a stretch of interrupt reports without wired button reports."""
        board = role == K.ROLE_MAINBOARD
        if board.any():
            for r in rows[board].tolist():
                d = batch.data_of(r)
                if len(d) < 18:
                    self._warn(d[0] if d else 0, "mainboard report shorter than 18 bytes", int(batch.offset[r]))
                    continue
                lens, sep, button, prox, ipd = wired.mainboard_status(d)
                objs.append((int(batch.index[r]) << 8, HeadsetStatus(self.name, float(batch.host_time_s[r]), button,
                                                                       lens, sep, prox, ipd)))
        unexpected = role == K.ROLE_NONE
        if unexpected.any():
            for r in rows[unexpected].tolist():
                d = batch.data_of(r)
                self._warn(d[0] if d else 0, f"data on unexpected endpoint {batch.endpoint[r] & 0x7F}",
                           int(batch.offset[r]), unknown=True)
        keep = (role == K.ROLE_IMU) | (role == K.ROLE_LIGHT) | (role == K.ROLE_RF)
        if not keep.any():
            return
        rows = rows[keep]
        st = self._state
        st[K.S_RF_V2] = int(st[K.S_MODE] == RAW1 or self._subtype not in ("tracker", "wand"))
        n_gen0, n_drop0 = int(st[K.S_CNT_GEN_DETECT]), int(st[K.S_CNT_LH2_DROPPED])
        (imu_tc, imu_raw, imu_seq, imu_ord, p_tc, p_hw, p_len, p_ord, s_tc, s_ch, s_ootx, s_gen, s_ord,
         w_tc, w_ch, w_hw, w_half, w_ord, l_rows, misc, err) = K.decode_reports(
            batch.buf, batch.data_off[rows], batch.data_len[rows], role[keep], batch.index[rows] << 8, st,
            True)
        self.counters["pulses_during_gen_detect"] += int(st[K.S_CNT_GEN_DETECT]) - n_gen0
        self.counters["raw0_pulses_dropped_lh2"] += int(st[K.S_CNT_LH2_DROPPED]) - n_drop0
        name = self.name
        if len(imu_tc):
            acc, gyro = self._scaler.scale_arrays(imu_raw)
            cols.append(EventColumns("imu", name, imu_ord, {
                "timecode": imu_tc, "accel_g": acc, "gyro_rad_s": gyro, "raw": imu_raw, "seq": imu_seq}))
            self.counters["imu"] += len(imu_tc)
        hw2s = self._hw_to_sensor
        if len(p_tc):
            cols.append(EventColumns("pulse", name, p_ord, {
                "timecode": p_tc, "sensor": hw2s[p_hw], "hw_sensor": p_hw, "length": p_len}))
            self.counters["pulse"] += len(p_tc)
        if len(s_tc):
            cols.append(EventColumns("sync", name, s_ord, {
                "timecode": s_tc, "channel": s_ch, "ootx": s_ootx, "gen": s_gen}))
        if len(w_tc):
            cols.append(EventColumns("sweep", name, w_ord, {
                "timecode": w_tc, "channel": w_ch, "sensor": hw2s[w_hw], "hw_sensor": w_hw, "half_clock": w_half}))
        self.counters["lh2"] += len(s_tc) + len(w_tc)
        for row in l_rows.tolist():
            objs.append((row[0], Lh2LfsrWord(name, row[1], int(hw2s[row[2]]), row[2], row[3], row[4], row[5])))
        # RF buttons, battery and disconnects carry the device clock where their report lies in the
        # stream (the latest timecode of the events decoded before it), not where a batch happened to end
        streams = ((imu_ord, imu_tc), (p_ord, p_tc), (s_ord, s_tc), (w_ord, w_tc))
        if len(misc):
            self._misc(misc, objs, _ClockAt(self._events_clock, *streams))
        for _, tc in streams:
            if len(tc):
                self._events_clock = max(self._events_clock, int(tc.max()))
        if len(err):
            for i, code in err.tolist():
                r = rows[i]
                d = batch.data_of(r)
                self._warn(d[0] if d else 0, K.ERROR_TEXT.get(code, f"error {code}"), int(batch.offset[r]),
                           unknown=code in K.UNKNOWN_CODES)

    def _misc(self, misc: np.ndarray, objs: list, clock: _ClockAt) -> None:
        name = self.name
        for row in misc.tolist():
            key, typ = row[K.M_ORDER], row[K.M_TYPE]
            tc = clock.at(key)
            if typ == K.MISC_BATTERY:
                b = row[K.M_BUTTONS]
                objs.append((key, Battery(name, tc, int((b & 0x7F) / 0x7F * 100), bool(b & 0x80))))
            elif typ == K.MISC_DISCONNECT:
                objs.append((key, Disconnect(name, tc)))
            elif typ == K.MISC_INPUT:
                fl = row[K.M_FLAGS]
                touches = None
                fingers = grip = padf = None
                if fl & K.F_KNUCKLES:
                    touches = 0
                    t = row[K.M_TOUCH]
                    for bit, bid in btn.KNUCKLES_TOUCH.items():
                        if t >> bit & 1:
                            touches |= 1 << bid
                    fingers = (row[K.M_F0] / 255.0, row[K.M_F1] / 255.0, row[K.M_F2] / 255.0, row[K.M_F3] / 255.0)
                    grip, padf = row[K.M_GRIP] / 255.0, row[K.M_PADF] / 255.0
                buttons = None
                if fl & K.F_BUTTONS:
                    mapping = btn.RF_KNUCKLES if self._subtype == "knuckles" else btn.RF_WAND
                    buttons, pad_touch = btn.map_bits(row[K.M_BUTTONS], mapping)
                    if touches is None:
                        touches = pad_touch
                evs = self._buttons.update(name, tc, buttons, touches)
                trigger = row[K.M_TRIGGER] / 255.0 if fl & K.F_TRIGGER else None
                px = row[K.M_PADX] / 32768.0 if fl & K.F_PAD else None
                py = row[K.M_PADY] / 32768.0 if fl & K.F_PAD else None
                evs.append(InputState(name, tc, self._buttons.buttons, self._buttons.touches, trigger, px, py,
                                      fingers, grip, padf))
                for j, ev in enumerate(evs):
                    objs.append((key + j, ev))

    # -- wired buttons (a few reports per second: plain Python) -------------------------------------
    def _button_report(self, data: bytes, offset: int, host_time_s: float, tc: int) -> list:
        if data[0] != 0x01:
            self._warn(data[0], "unknown report on the buttons endpoint", offset, unknown=True)
            return []
        if len(data) < 3:
            self._warn(1, "button report too short", offset)
            return []
        typ = wired.button_report_type(data)
        if typ == 0x0100:
            if len(data) < 0x1C:
                self._warn(1, "button input report too short", offset)
                return []
            bits, trigger, px, py = wired.button_input(data)
            b, t = btn.map_bits(bits, self._wired_map)
            out: list = self._buttons.update(self.name, tc, b, t)
            out.append(InputState(self.name, tc, b, t, trigger, px, py))
            return out
        if typ == 0x0400 and len(data) > 14:
            return [Battery(self.name, tc, data[14] & 0x7F, bool(data[14] & 0x80))]
        if typ == 0x0800 and len(data) > 20:
            ipd, prox, on_face = wired.headset_0x0800(data)
            return [HeadsetStatus(self.name, host_time_s, None, None, None, prox, ipd, on_face)]
        return []


class _ClockAt:
    """The device clock (64-bit ticks, the latest IMU or light timecode) as it stood just before a
    given order key of a run: ``at(key)``; ``before`` where the run started."""

    def __init__(self, before: int, *streams: tuple[np.ndarray, np.ndarray]) -> None:
        self.before = before
        parts = [(o, t) for o, t in streams if len(o)]
        if parts:
            order = np.concatenate([o for o, _ in parts])
            tcs = np.concatenate([t for _, t in parts]).astype(np.int64)
            srt = np.argsort(order, kind="stable")
            self._ord = order[srt]
            self._max = np.maximum.accumulate(tcs[srt])
        else:
            self._ord = np.zeros(0, np.int64)
            self._max = np.zeros(0, np.int64)

    def at(self, key: int) -> int:
        i = int(np.searchsorted(self._ord, key, "left"))
        return self.before if i == 0 else max(self.before, int(self._max[i - 1]))


def _version_info(name: str, data: bytes) -> DeviceInfo:
    revision, board = struct.unpack_from("<II", data, 1)
    fw_name = bytes(b & 0x7F for b in data[9:9 + 32]).split(b"\x00", 1)[0].decode("ascii", "replace")
    hw_id = struct.unpack_from("<I", data, 41)[0] if len(data) >= 45 else 0
    fpga = ""
    if len(data) >= 53:
        major, minor, patch = struct.unpack_from("<HBB", data, 49)
        fpga = f"{major}.{minor}.{patch}"
    return DeviceInfo(name, revision, board, fw_name, hw_id, fpga)
