"""LH1 (Vive 1.0 base stations): raw light pulses of one device to sweep angles and OOTX bits.

The decision rules are those of libsurvive's default "StateBased" disambiguator
(``src/disambiguator_statebased.c``) and its angle step (``src/survive_process_gen1.c``), whose
``A`` lines are the oracle; written anew here.

**Syncs.** Every base station flashes a sync pulse whose length codes three bits,
``acode = skip<<2 | data<<1 | axis``, nominally ``2750 + 500*acode`` ticks long (a pulse of
2550..6549 ticks is acode ``(len - 2550) // 500``).  ``axis`` tells which rotor sweeps next
(0 = the x sweep, 1 = the y sweep), ``skip`` that this station does *not* sweep, ``data`` is one
bit of its OOTX stream.

**Schedule** (ticks, 48 MHz; one cycle is 1.6 M ticks = 33.3 ms, 0.8 M in single-station mode):

====== ===================================== ============================
offset  syncs (station 1 first, 0 after 20k)  then, for 360 k ticks
====== ===================================== ============================
0       1: acode 4 (skip), 0: acode 0          station 0 sweeps x
400 k   1: acode 5 (skip), 0: acode 1          station 0 sweeps y
800 k   1: acode 0, 0: acode 4 (skip)          station 1 sweeps x
1.2 M   1: acode 1, 0: acode 5 (skip)          station 1 sweeps y
====== ===================================== ============================

Stations are numbered as libsurvive numbers them: ``lighthouse`` 1 is the one whose sync comes
first in each 400 k window ("B", the master in a two-station setup), 0 the one 20 k ticks later.
With a single station (mode A, 60 Hz) the first half of the table repeats every 800 k ticks.

**Lock.** The first 200 pulses are ignored (they are often partial).  Pulses of 2250..6750 ticks
are taken as sync candidates; overlapping ones form one sync (start = the earliest start,
length = the longest).  The last 12 syncs are tested against each place in the schedule (and
against the 60 Hz schedule); a place that explains all 12 (length within 500 ticks of the
expected acode with or without the data bit, time within 500 ticks) locks the state machine.

**Tracking.** Each pulse is placed in the schedule by its centre time; a change of window closes
the previous one.  Leaving a sync window re-anchors that station's cycle offset to the sync's start
and yields its data bit; leaving a sweep window yields the sweep's hits: per sensor the longest
pulse (< 10000 ticks), kept only if its length is within ``[avg/4, 3*avg]`` of that sweep's mean
length (mean over hits longer than 100 ticks).  A confidence score rises by one per matching sync
pulse (to 100) and falls by 3 per sync pulse that matches neither acode (more than 800 ticks off),
by one per sweep hit longer than 3000 ticks and by 10 per second of silence; the lock is lost
(``lost``) when a mismatching sync pulse meets a confidence below 3, after a silence longer than
the confidence allows, or when the confidence sinks below ``LOST_CONFIDENCE`` (-100; an addition
to libsurvive's rules, for a schedule that slipped so far that its syncs land in sweep windows).  Output (angles and OOTX bits) flows only while the confidence is above 80.

**Angle.** ``timeinsweep`` = hit centre (``start + length // 2``) minus the start of the sweeping
station's own sync; ``angle = (timeinsweep - 200000) * pi / 400000`` radians (0 = straight ahead
of the station, at 200 k ticks = 4.17 ms; the angle grows with time, i.e. in the rotor's
direction); hits later than 400 k ticks are rejected (``late_hits``).  libsurvive's reprojection
(``solver.model_lh1``) takes this convention: zero calibration gives x = -atan2(X, -Z),
y = atan2(Y, -Z) in the station frame.

All times are 48 MHz ticks, 64-bit.
"""

from __future__ import annotations

from decoder.events import SweepAngle
from decoder.ootx import OotxDecoder

__all__ = ["Lh1Disambiguator", "acode_of_length", "acode_timing", "STATE_NAMES"]

PULSE_WINDOW = 20_000
CAPTURE_WINDOW = 360_000
LOWER_SYNC_TIME = 2250
UPPER_SYNC_TIME = 6750
SYNC_HISTORY_LEN = 12
STABILIZE_PULSES = 200
LIGHT_MIN_LENGTH = 100
SWEEP_MAX_LENGTH = 10_000
TIMECENTER_TICKS = 200_000
ANGLE_PER_TICK = 1.0 / TIMECENTER_TICKS * 3.14159265359 / 2.0  # libsurvive's constant for pi
TICKS_PER_SECOND = 48_000_000
_FAR = 1 << 62  # a time after every real one
LOST_CONFIDENCE = -100
"""Below this confidence the lock is dropped and searched anew.  libsurvive drops it only on a
mismatching sync pulse inside a sync window (or a silence); when the schedule slips so that every
sync falls into sweep windows, its confidence only sinks.  Here the lock is dropped too once
the sync-length pulses seen inside sweeps (one point each) have pushed it this low."""

# (acode, lighthouse, is_sweep, window) per state; 0 = unknown, 13 = end of cycle
_PARAMS: tuple[tuple[int, int, bool, int], ...] = (
    (0, -1, False, 0),
    (4, 1, False, PULSE_WINDOW),      # 1      0: station 1 skips, x
    (0, 0, False, PULSE_WINDOW),      # 2     20k: station 0, x
    (4, 0, True, CAPTURE_WINDOW),     # 3     40k: station 0 sweeps x
    (5, 1, False, PULSE_WINDOW),      # 4    400k
    (1, 0, False, PULSE_WINDOW),      # 5    420k
    (1, 0, True, CAPTURE_WINDOW),     # 6    440k: station 0 sweeps y
    (0, 1, False, PULSE_WINDOW),      # 7    800k
    (4, 0, False, PULSE_WINDOW),      # 8    820k
    (4, 1, True, CAPTURE_WINDOW),     # 9    840k: station 1 sweeps x
    (1, 1, False, PULSE_WINDOW),      # 10  1200k
    (5, 0, False, PULSE_WINDOW),      # 11  1220k
    (5, 1, True, CAPTURE_WINDOW),     # 12  1240k: station 1 sweeps y
    (0, -1, False, 0),                # 13  1600k
)
STATE_NAMES = (
    "unknown", "wait B acode4", "wait A acode0", "sweep A x", "wait B acode5", "wait A acode1",
    "sweep A y", "wait B acode0", "wait A acode4", "sweep B x", "wait B acode1", "wait A acode5",
    "sweep B y", "end",
)
_LS_END = 13
_LS_WAIT_B_ACODE0 = 7  # end of the 60 Hz single-station cycle
_ACODE = tuple(p[0] for p in _PARAMS)
_LH = tuple(p[1] for p in _PARAMS)
_SWEEP = tuple(p[2] for p in _PARAMS)
_OFFSETS: tuple[int, ...]
_o = []
_acc = 0
for _p in _PARAMS:
    _o.append(_acc)
    _acc += _p[3]
_OFFSETS = tuple(_o)
del _o, _acc, _p


def acode_timing(acode: int) -> int:
    """Nominal sync pulse length of ``acode`` in ticks (2750 + 500*acode)."""
    return 3000 + (acode & 1) * 500 + ((acode >> 1) & 1) * 1000 + ((acode >> 2) & 1) * 2000 - 250


_TIMING = tuple(acode_timing(a) for a in range(8))


def acode_of_length(length: int) -> int:
    """The acode a sync pulse of ``length`` ticks carries, or -1 if it is no sync length."""
    if length < 2550 or length >= 6550:
        return -1
    return (length - 2550) // 500


def _find_by_offset(offset: int) -> tuple[int, int]:
    """The state whose start is closest to ``offset`` (ticks into the cycle) and the distance;
    a sweep window extends to within 1000 ticks of the next state's start."""
    offs = _OFFSETS
    for i in range(2, _LS_END + 1):
        if offs[i] > offset:
            d_last = offset - offs[i - 1]
            d_this = offs[i] - offset
            this = d_last > d_this
            if _SWEEP[i - 1] and d_this > 1000:
                this = False
            return (i, d_this) if this else (i - 1, d_last)
    return _LS_END, offset - offs[_LS_END]


def _state_ranges() -> tuple[tuple[int, int], ...]:
    """Offsets ``[lo, hi)`` that map to each state (found at the boundaries, exactly)."""
    offs = _OFFSETS
    res: list[tuple[int, int]] = [(0, 0)] * (_LS_END + 1)
    bounds = []
    for i in range(2, _LS_END + 1):
        a, b = offs[i - 1], offs[i]
        if _SWEEP[i - 1]:
            split = b - 1000  # d_this > 1000 keeps the sweep: offset >= b - 1000 switches
            # d_last > d_this also needs to hold there; the windows are long so it does
        else:
            # d_last > d_this  <=>  offset - a > b - offset  <=>  offset > (a + b) / 2
            split = (a + b) // 2 + 1
        bounds.append((i - 1, a, split))
        bounds.append((i, split, b))
    # merge consecutive ranges of the same state
    merged: dict[int, list[tuple[int, int]]] = {}
    for s, lo, hi in bounds:
        merged.setdefault(s, []).append((lo, hi))
    for s, parts in merged.items():
        parts.sort()
        lo, hi = parts[0]
        for a, b in parts[1:]:
            if a == hi:
                hi = b
        res[s] = (lo, hi)
    return tuple(res)


_RANGE = _state_ranges()
_RANGE_LO = tuple(r[0] for r in _RANGE)
_RANGE_HI = tuple(r[1] for r in _RANGE)


class Lh1Disambiguator:
    """The LH1 state machine of one device.

    ``pulse(light_pulse)`` (or ``push(timecode, sensor, length)``; ticks, ``sensor`` the model
    index) takes one pulse and returns ``[]`` or a list of outputs: ``SweepAngle`` events (gen 1)
    and ``("ootx", lighthouse, BaseStationCalibration)`` when a station's OOTX frame completes
    with a good CRC.  OOTX bits: each sync of a station that is left while confident gives its data
    bit to that station's decoder (``ootx[lighthouse]``); a sync window passed without a pulse, or
    skipped over within one cycle, gives an unknown bit (``missed_bits``), so that a short dropout
    costs one bit and not the whole frame's alignment.

    Counters: ``ignored`` (pulses before stabilising), ``bad_sensor``, ``lost`` (lock lost),
    ``locks``, ``sync_errors`` (sync pulses matching no acode), ``rejected_hits`` (sweep hits
    outside ``[avg/4, 3*avg]`` or with no locked confidence), ``late_hits``, ``angles``, ``syncs``.
    """

    __slots__ = ("sensor_count", "state", "confidence", "stabilize", "failures", "last_ts",
                 "last_was_sync", "first_sync_ts", "longest_sync", "history",
                 "history_pos", "mod_offset", "sweep_len", "sweep_ts", "single_60hz",
                 "ignored", "bad_sensor", "lost", "locks", "sync_errors",
                 "rejected_hits", "late_hits", "angles", "syncs", "out_of_order", "_group",
                 "_lo", "_hi", "_base", "_touched", "legacy", "_sync_error_limit", "_sweep_max",
                 "_light_min", "_is_sweep", "_acc_lo", "_acc_hi", "device", "ootx", "missed_bits")

    def __init__(self, sensor_count: int = 32, legacy: bool = False, device: str = "") -> None:
        self.device = device
        self.ootx: dict[int, OotxDecoder] = {}  # per lighthouse (0/1)
        self.missed_bits = 0
        self.sensor_count = sensor_count
        # ``legacy``: the rules of libsurvive before 2020 (the disambiguator that wrote
        # lh1_test_cal.rec.gz): sync pulses may be 1250 ticks off their acode, sweep hits must be
        # shorter than 7000 ticks, the sweep's minimum hit length is 10 ticks, every hit counts
        # for the mean, the lock search only tries places whose acode matches the last sync and
        # overlap is measured without clipping.
        self.legacy = legacy
        self._sync_error_limit = 1250 if legacy else 800
        self._sweep_max = 7000 if legacy else SWEEP_MAX_LENGTH
        self._light_min = 0 if legacy else LIGHT_MIN_LENGTH
        self.state = 0
        self.confidence = 0
        self.stabilize = 0
        self.failures = 0
        self.last_ts = 0
        self.last_was_sync = False
        self.first_sync_ts = _FAR  # start of the running sync (earliest pulse), _FAR = none
        self.longest_sync = 0      # its length (longest pulse); 0 = no pulse registered yet
        self.history: list[tuple[int, int]] = [(0, 0)] * SYNC_HISTORY_LEN  # (start, length)
        self.history_pos = 0
        self.mod_offset = [0, 0]
        self.sweep_len = [0] * sensor_count
        self.sweep_ts = [0] * sensor_count
        self._touched: list[int] = []
        self.single_60hz = False
        self.ignored = 0
        self.bad_sensor = 0
        self.lost = 0
        self.locks = 0
        self.sync_errors = 0
        self.rejected_hits = 0
        self.late_hits = 0
        self.angles = 0
        self.syncs = 0
        self.out_of_order = 0
        self._group = _OFFSETS[_LS_END]
        self._lo = 0
        self._hi = 0
        self._base = 0
        self._is_sweep = False
        self._acc_lo = 0  # sync pulse lengths accepted in the current sync window: [lo, hi]
        self._acc_hi = 0

    # ----------------------------------------------------------------- status
    @property
    def locked(self) -> bool:
        """The state machine knows where in the schedule it is (not necessarily confident yet)."""
        return self.state != 0

    @property
    def emitting(self) -> bool:
        """Angles and OOTX bits flow (locked with confidence above 80)."""
        return self.state != 0 and self.confidence > 80

    @property
    def state_name(self) -> str:
        return STATE_NAMES[self.state]

    # ----------------------------------------------------------------- helpers
    def _reset_sync(self) -> None:
        self.first_sync_ts = _FAR  # start of the running sync (earliest pulse), _FAR = none
        self.longest_sync = 0      # its length (longest pulse); 0 = no pulse registered yet

    def _register_sync(self, ts: int, length: int) -> None:
        if ts < self.first_sync_ts:
            self.first_sync_ts = ts
        if length > self.longest_sync:
            self.longest_sync = length

    def _add_history(self, ts: int, length: int) -> None:
        if length:
            self.history[self.history_pos] = (ts, length)
            self.history_pos = (self.history_pos + 1) % SYNC_HISTORY_LEN

    def _set_state(self, new_state: int) -> None:
        if new_state >= _LS_END:
            new_state = 1
        self.state = new_state
        if new_state == 0:
            self.history = [(0, 0)] * SYNC_HISTORY_LEN
            self.history_pos = 0
            self.single_60hz = False
        self._reset_sync()
        for i in self._touched:
            self.sweep_len[i] = 0
            self.sweep_ts[i] = 0
        self._touched = []
        self._update_window()

    def _update_window(self) -> None:
        s = self.state
        self._group = _OFFSETS[_LS_WAIT_B_ACODE0 if self.single_60hz else _LS_END]
        self._is_sweep = _SWEEP[s]
        if s == 0:
            self._lo = self._hi = 0
            return
        self._lo = _RANGE_LO[s]
        self._hi = _RANGE_HI[s]
        self._base = self.mod_offset[_LH[s]]
        # a sync pulse is within the error limit of the acode with or without the data bit
        t = _TIMING[_ACODE[s]]
        lim = self._sync_error_limit
        self._acc_lo = t - lim
        self._acc_hi = t + 1000 + lim

    def _inliers(self, guess_mod: int, test60: bool) -> int:
        group = _OFFSETS[_LS_WAIT_B_ACODE0 if test60 else _LS_END]
        n = 0
        for ts, length in self.history:
            if length <= 0:
                break
            st, err_off = _find_by_offset((ts - guess_mod) % group)
            if _SWEEP[st]:
                continue
            if test60 and _LH[st]:
                continue
            a = _ACODE[st]
            e = min(abs(_TIMING[a] - length), abs(_TIMING[a | 2] - length))
            if e < 500 and err_off < 500:
                n += 1
        return n

    def _end_sync(self) -> int:
        if self.longest_sync:
            self._add_history(self.first_sync_ts, self.longest_sync)
        ts, length = self.history[(self.history_pos + SYNC_HISTORY_LEN - 1) % SYNC_HISTORY_LEN]
        want = (acode_of_length(length) & 5) if self.legacy else -1
        for guess in range(1, _LS_END):
            if _SWEEP[guess]:
                continue
            if want >= 0 and _ACODE[guess] != want:
                continue
            guess_mod = ts - _OFFSETS[guess]
            for test60 in ((False, True) if guess < _LS_WAIT_B_ACODE0 else (False,)):
                if self._inliers(guess_mod, test60) > SYNC_HISTORY_LEN - 1:
                    self.mod_offset[0] = self.mod_offset[1] = guess_mod
                    self.single_60hz = test60
                    return guess
        return 0

    def _attempt_find_state(self, ts: int, length: int) -> int:
        if LOWER_SYNC_TIME <= length <= UPPER_SYNC_TIME:
            if self.longest_sync:
                a_ts, a_len = self.first_sync_ts, self.longest_sync
            else:
                a_ts = a_len = 0
            # overlap of the running sync with this pulse, more than half the sync's length?
            if a_ts <= ts:
                x_ts, x_len, y_ts, y_len = a_ts, a_len, ts, length
            else:
                x_ts, x_len, y_ts, y_len = ts, length, a_ts, a_len
            x_end = x_ts + x_len
            if self.legacy:
                overlap = x_end - y_ts if x_ts < y_ts and x_end > y_ts else 0
            elif x_end >= y_ts:
                overlap = min(y_ts + y_len, x_end) - y_ts
            else:
                overlap = 0
            overlaps = overlap > a_len // 2
            if not self.last_was_sync or not overlaps:
                if self.last_was_sync:
                    new_state = self._end_sync()
                    if new_state:
                        return new_state
                self._reset_sync()
            self._register_sync(ts, length)
            self.last_was_sync = True
        else:
            if self.last_was_sync:
                new_state = self._end_sync()
                if new_state:
                    return new_state
            self.last_was_sync = False
        return 0

    # ----------------------------------------------------------------- the transition
    def _change_state(self, new_state: int, out: list) -> None:
        s = self.state
        group = self._group
        if not _SWEEP[s]:
            if self.longest_sync > 0:
                ts0 = self.first_sync_ts
                length = self.longest_sync
                self._add_history(ts0, length)
                lh = _LH[s]
                self.mod_offset[lh] = ts0 - _OFFSETS[s]
                a = _ACODE[s]
                if abs(_TIMING[a | 2] - length) < abs(_TIMING[a] - length):
                    a |= 2
                if self.confidence > 80:
                    self.syncs += 1
                    self._bits(self._missed(s, new_state), lh, (a >> 1) & 1, out)
            elif self.confidence > 80:
                # a sync window without any pulse: that station's bit was missed
                self._bits(self._missed(s, new_state), _LH[s], -1, out)
        else:
            lh = _LH[s]
            sweep_len = self.sweep_len
            sweep_ts = self.sweep_ts
            touched = sorted(self._touched)
            total = 0
            cnt = 0
            for i in touched:
                v = sweep_len[i]
                if v > self._light_min:
                    total += v
                    cnt += 1
            if cnt:
                minl = 10 if self.legacy else (total + (cnt * 4) // 2) // (cnt * 4)
                maxl = 3 * ((total + cnt // 2) // cnt)
                base = self.mod_offset[lh]
                ref = _OFFSETS[s - 1 - lh]
                emit = self.confidence > 80
                axis = _ACODE[s] & 1
                dev = self.device
                for i in touched:
                    length = sweep_len[i]
                    if length <= 0:
                        continue
                    if length < minl or length > maxl:
                        self.rejected_hits += 1
                        continue
                    ts = sweep_ts[i]
                    tis = (ts + length // 2 - base) % group - ref
                    if not emit:
                        self.rejected_hits += 1
                        continue
                    if tis > 2 * TIMECENTER_TICKS:
                        self.late_hits += 1
                        continue
                    self.angles += 1
                    out.append(_new(SweepAngle, (dev, 1, lh, i, axis, ts,
                                                 (tis - TIMECENTER_TICKS) * ANGLE_PER_TICK, length)))
            else:
                self.rejected_hits += len(touched)
        self._set_state(new_state)

    def _bits(self, missed: list[int], lh: int, bit: int, out: list) -> None:
        """OOTX: unknown bits for the skipped syncs, then this sync's bit (-1 if it was missed)."""
        for m in missed:
            self._bit(m, -1, out)
        self._bit(lh, bit, out)

    def _bit(self, lh: int, bit: int, out: list) -> None:
        if bit < 0:
            self.missed_bits += 1
        dec = self.ootx.get(lh)
        if dec is None:
            dec = self.ootx[lh] = OotxDecoder(gen=1)
        cal = dec.push(bit)
        if cal is not None:
            out.append(("ootx", lh, cal))

    def _missed(self, s: int, new_state: int) -> list[int]:
        """Stations whose sync windows lie strictly between state ``s`` and ``new_state``."""
        if new_state == s + 1 or new_state == 0:
            return []
        end = _LS_WAIT_B_ACODE0 if self.single_60hz else _LS_END
        n = end - 1
        if new_state >= end:
            new_state = 1
        k = (new_state - s) % n
        out = []
        st = s
        for _ in range(k - 1):
            st = st + 1
            if st >= end:
                st = 1
            if not _SWEEP[st]:
                out.append(_LH[st])
        return out

    # ----------------------------------------------------------------- the entry point
    def push(self, ts: int, sensor: int, length: int) -> list:
        """One pulse: start ``ts`` and ``length`` in ticks, ``sensor`` the model sensor index.

        Returns ``[]`` or a list of ``SweepAngle`` and ``("ootx", lighthouse, calibration)``.
        """
        return self.pulse((self.device, ts, sensor, sensor, length))

    def pulse(self, ev: tuple) -> list:
        """One ``LightPulse`` (or a tuple ``(device, timecode, sensor, hw_sensor, length)``)."""
        _, ts, sensor, _, length = ev
        if sensor >= self.sensor_count or sensor < 0:
            self.bad_sensor += 1
            return _NONE
        if self.state == 0:
            return self._unlocked(ts, length)
        gap = ts - self.last_ts
        if gap > TICKS_PER_SECOND or gap < 0:
            if gap < 0:
                self.out_of_order += 1
                gap = -gap
            if gap > TICKS_PER_SECOND and self._timeout(gap):
                return _NONE
        self.last_ts = ts
        out = _NONE
        off = (ts + (length >> 1) - self._base) % self._group
        if off < self._lo or off >= self._hi:
            new_state = _find_by_offset(off)[0]
            if new_state != self.state:
                out = []
                self._change_state(new_state, out)
        if self._is_sweep:
            sl = self.sweep_len
            old = sl[sensor]
            if old < length < self._sweep_max:
                if length > 3000:
                    # a sync-length pulse inside a sweep: the schedule may have slipped
                    self.confidence -= 1
                    if self.confidence < LOST_CONFIDENCE:
                        self._set_state(0)
                        self.lost += 1
                        return out
                if old == 0:
                    self._touched.append(sensor)
                sl[sensor] = length
                self.sweep_ts[sensor] = ts
            return out
        if length < 400:
            return out
        if length < self._acc_lo or length > self._acc_hi:
            self.sync_errors += 1
            if self.confidence < 3:
                self._set_state(0)
                self.lost += 1
            self.confidence -= 3
            return out
        c = self.confidence
        if c < 100:
            self.confidence = c + 1
        if ts < self.first_sync_ts:
            self.first_sync_ts = ts
        if length > self.longest_sync:
            self.longest_sync = length
        return out

    def _unlocked(self, ts: int, length: int) -> list:
        if type(length) is not int:
            raise TypeError(f"pulse length {length!r} is not an int")
        if self.stabilize < STABILIZE_PULSES:
            self.stabilize += 1
            self.ignored += 1
            return _NONE
        new_state = self._attempt_find_state(ts, length)
        if new_state:
            self.confidence = 0
            self.failures = 0
            self.locks += 1
            self._set_state(new_state)
        else:
            self.failures += 1
        self.last_ts = ts
        return _NONE

    def _timeout(self, gap: int) -> bool:
        """More than a second without light: lose 10 confidence per second; True if lost."""
        penalty = gap // TICKS_PER_SECOND * 10
        if self.confidence < penalty:
            self._set_state(0)
            self.lost += 1
            return True
        self.confidence -= penalty
        return False


_NONE: list = []
_new = tuple.__new__
