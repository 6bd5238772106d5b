"""Compiled (numba) LH1 state machine: raw light pulses of one device to sweep angles and OOTX bits.

This is the only implementation of the rules described in ``decoder.lh1_disambiguator`` (libsurvive's
StateBased disambiguator and its gen-1 angle step); :class:`decoder.lh1_disambiguator.Lh1Disambiguator`
holds the state and calls :func:`lh1_run` for whole columns of pulses (captures) and
:func:`lh1_one` for one pulse (live devices, ``push``).  Both go through :func:`_pulse`.

State: one int64 vector per device (layout: the ``S_*`` constants; ``new_state`` makes one),
updated in place so that consecutive calls continue exactly where the last one stopped.

Outputs go into caller-owned buffers, with cursors ``st[S_NOUT]`` / ``st[S_NBITS]`` (reset at the
start of every call):

* ``out_i`` int64 ``(6, cap)``: rows ``O_LH`` (lighthouse 0/1), ``O_SENSOR``, ``O_AXIS``,
  ``O_TC`` (hit start, ticks), ``O_LEN`` (pulse length, ticks), ``O_ORDER`` (the ``order`` of the
  pulse whose arrival closed the sweep); ``out_f`` float64 ``(cap,)``: the angle, radians.
* ``bits`` int64 ``(4, capb)``: OOTX data bits in stream order, rows ``B_LH``, ``B_BIT`` (0, 1,
  -1 = unknown, or ``BREAK`` = that station's stream lost its alignment: the lock was lost),
  ``B_ORDER``, ``B_COUNT`` (the bit repeated that many times: the unknown bits of the sync windows
  a gap skipped come as one entry per station).

OOTX alignment: every sync window the schedule passes is one bit of its station's stream.  Once bits
flow (a sync window closed with confidence above 80), a window closed with less confidence gives an
unknown bit, the windows skipped between two pulses (also when leaving a sweep window, and the whole
cycles of a dark gap) give unknown bits, and losing the lock gives a ``BREAK`` to every station seen.

``lh1_run`` stops before a pulse when the buffers have less room than one pulse may need
(``sensor_count`` angles, ``BITS_PER_EVENT`` bits) and returns the index of the next pulse.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from decoder.timecode import TICKS_PER_SECOND

# Every kernel here is compiled without numba's reference counting (``_nrt=False``: none of them
# allocates) and releases the GIL: numba otherwise pays two atomic operations for every array
# passed to a helper, per light event.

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
FAR = 1 << 62  # a time after every real one
LOST_CONFIDENCE = -100

# (acode, lighthouse, is_sweep, window) per state; 0 = unknown, 13 = end of cycle
PARAMS: tuple[tuple[int, int, bool, int], ...] = (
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
LS_END = 13
LS_WAIT_B_ACODE0 = 7  # end of the 60 Hz single-station cycle


def acode_timing(acode: int) -> int:
    """Nominal sync pulse length of ``acode`` in ticks (2750 + 500*acode)."""
    return 3000 + (acode & 1) * 500 + ((acode >> 1) & 1) * 1000 + ((acode >> 2) & 1) * 2000 - 250


def _offsets() -> list[int]:
    out, acc = [], 0
    for p in PARAMS:
        out.append(acc)
        acc += p[3]
    return out


def _state_ranges(offs: list[int], sweep: list[bool]) -> list[tuple[int, int]]:
    """Offsets ``[lo, hi)`` that map to each state under ``_find_by_offset`` (exact boundaries):
    a sync window is split from its successor at the midpoint, a sweep window 1000 ticks before the
    next state's start."""
    res: list[tuple[int, int]] = [(0, 0)] * (LS_END + 1)
    bounds = []
    for i in range(2, LS_END + 1):
        a, b = offs[i - 1], offs[i]
        split = b - 1000 if sweep[i - 1] else (a + b) // 2 + 1
        bounds.append((i - 1, a, split))
        bounds.append((i, split, b))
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
    return res


_OFFS_L = _offsets()
_SWEEP_L = [p[2] for p in PARAMS]
_RANGES_L = _state_ranges(_OFFS_L, _SWEEP_L)
OFFS = np.array(_OFFS_L, np.int64)
ACODE = np.array([p[0] for p in PARAMS], np.int64)
LH = np.array([p[1] for p in PARAMS], np.int64)
SWEEP = np.array([1 if p[2] else 0 for p in PARAMS], np.int64)
TIMING = np.array([acode_timing(a) for a in range(8)], np.int64)
RANGE_LO = np.array([r[0] for r in _RANGES_L], np.int64)
RANGE_HI = np.array([r[1] for r in _RANGES_L], np.int64)

# -- state vector layout -----------------------------------------------------------------------
S_STATE = 0
S_CONF = 1
S_STAB = 2
S_FAIL = 3
S_LAST_TS = 4
S_LAST_WAS_SYNC = 5
S_FIRST_SYNC = 6      # start of the running sync (earliest pulse), FAR = none
S_LONGEST = 7         # its length (longest pulse); 0 = no pulse registered yet
S_HPOS = 8
S_MOD0 = 9            # cycle offset of station 0 (S_MOD0 + 1: station 1)
S_SINGLE60 = 11
S_GROUP = 12          # cycle length in use
S_LO = 13             # offsets [lo, hi) of the current state
S_HI = 14
S_BASE = 15           # the cycle offset the current state is measured from
S_IS_SWEEP = 16
S_ACC_LO = 17         # sync pulse lengths accepted in the current sync window: [lo, hi]
S_ACC_HI = 18
S_LEGACY = 19
S_SYNC_ERR_LIM = 20
S_SWEEP_MAX = 21
S_LIGHT_MIN = 22
S_NSENS = 23
S_NOUT = 24           # output cursors of the running call
S_NBITS = 25
# counters
S_IGNORED = 30
S_BAD_SENSOR = 31
S_LOST = 32
S_LOCKS = 33
S_SYNC_ERRORS = 34
S_REJECTED_HITS = 35
S_LATE_HITS = 36
S_ANGLES = 37
S_SYNCS = 38
S_OUT_OF_ORDER = 39
S_MISSED_BITS = 40
S_FLOWING = 41        # OOTX bits flow since the last lock (a confident sync window gave one)
S_SEEN = 42           # (+ lighthouse) that station's OOTX stream has had a bit
S_HIST = 48                      # SYNC_HISTORY_LEN (start, length) pairs
S_SWEEP_LEN = S_HIST + 2 * SYNC_HISTORY_LEN  # sensor_count lengths, then sensor_count starts

COUNTERS = {
    "ignored": S_IGNORED, "bad_sensor": S_BAD_SENSOR, "lost": S_LOST, "locks": S_LOCKS,
    "sync_errors": S_SYNC_ERRORS, "rejected_hits": S_REJECTED_HITS, "late_hits": S_LATE_HITS,
    "angles": S_ANGLES, "syncs": S_SYNCS, "out_of_order": S_OUT_OF_ORDER, "missed_bits": S_MISSED_BITS,
}

O_LH, O_SENSOR, O_AXIS, O_TC, O_LEN, O_ORDER = range(6)
B_LH, B_BIT, B_ORDER, B_COUNT = range(4)
BITS_PER_EVENT = 16  # at most two entries of skipped windows, the window left, two breaks
BREAK = -2
_I64 = np.int64
"""Constants passed to compiled helpers go through ``_I64``: a bare literal would make numba compile
another specialisation of the helper (and of everything it calls) for that literal."""


def new_state(sensor_count: int, legacy: bool) -> np.ndarray:
    """A fresh state vector (unlocked, nothing seen).

    ``legacy``: the rules of libsurvive before 2020 (the disambiguator that wrote
    lh1_test_cal.rec.gz): sync pulses may be 1250 ticks off their acode, sweep hits must be shorter
    than 7000 ticks, the sweep's minimum hit length is 10 ticks, every hit counts for the mean, the
    lock search only tries places whose acode matches the last sync and overlap is measured without
    clipping."""
    n = max(int(sensor_count), 0)
    st = np.zeros(S_SWEEP_LEN + 2 * n, np.int64)
    st[S_FIRST_SYNC] = FAR
    st[S_GROUP] = OFFS[LS_END]
    st[S_LEGACY] = 1 if legacy else 0
    st[S_SYNC_ERR_LIM] = 1250 if legacy else 800
    st[S_SWEEP_MAX] = 7000 if legacy else SWEEP_MAX_LENGTH
    st[S_LIGHT_MIN] = 0 if legacy else LIGHT_MIN_LENGTH
    st[S_NSENS] = n
    return st


# -- helpers -------------------------------------------------------------------------------------
@njit(cache=True, nogil=True, _nrt=False)
def _find_by_offset(offset):
    """The state whose start is closest to ``offset`` (ticks into the cycle) and the distance;
    a sweep window extends to within 1000 ticks of the next state's start."""
    for i in range(2, LS_END + 1):
        if OFFS[i] > offset:
            d_last = offset - OFFS[i - 1]
            d_this = OFFS[i] - offset
            this = d_last > d_this
            if SWEEP[i - 1] != 0 and d_this > 1000:
                this = False
            if this:
                return i, d_this
            return i - 1, d_last
    return LS_END, offset - OFFS[LS_END]


@njit(cache=True, nogil=True, _nrt=False)
def acode_of_length(length):
    """The acode a sync pulse of ``length`` ticks carries, or -1 if it is no sync length."""
    if length < 2550 or length >= 6550:
        return -1
    return (length - 2550) // 500


@njit(cache=True, nogil=True, _nrt=False)
def _add_history(st, ts, length):
    if length:
        p = st[S_HPOS]
        st[S_HIST + 2 * p] = ts
        st[S_HIST + 2 * p + 1] = length
        st[S_HPOS] = (p + 1) % SYNC_HISTORY_LEN


@njit(cache=True, nogil=True, _nrt=False)
def _update_window(st):
    s = st[S_STATE]
    st[S_GROUP] = OFFS[LS_WAIT_B_ACODE0] if st[S_SINGLE60] else OFFS[LS_END]
    st[S_IS_SWEEP] = SWEEP[s]
    if s == 0:
        st[S_LO] = 0
        st[S_HI] = 0
        return
    st[S_LO] = RANGE_LO[s]
    st[S_HI] = RANGE_HI[s]
    st[S_BASE] = st[S_MOD0 + LH[s]]
    # a sync pulse is within the error limit of the acode with or without the data bit
    t = TIMING[ACODE[s]]
    lim = st[S_SYNC_ERR_LIM]
    st[S_ACC_LO] = t - lim
    st[S_ACC_HI] = t + 1000 + lim


@njit(cache=True, nogil=True, _nrt=False)
def _set_state(st, new_state):
    if new_state >= LS_END:
        new_state = 1
    st[S_STATE] = new_state
    if new_state == 0:
        for k in range(2 * SYNC_HISTORY_LEN):
            st[S_HIST + k] = 0
        st[S_HPOS] = 0
        st[S_SINGLE60] = 0
    st[S_FIRST_SYNC] = FAR
    st[S_LONGEST] = 0
    n = st[S_NSENS]
    for k in range(S_SWEEP_LEN, S_SWEEP_LEN + 2 * n):
        st[k] = 0
    _update_window(st)


@njit(cache=True, nogil=True, _nrt=False)
def _inliers(st, guess_mod, test60):
    group = OFFS[LS_WAIT_B_ACODE0] if test60 else OFFS[LS_END]
    n = 0
    for k in range(SYNC_HISTORY_LEN):
        ts = st[S_HIST + 2 * k]
        length = st[S_HIST + 2 * k + 1]
        if length <= 0:
            break
        s, err_off = _find_by_offset((ts - guess_mod) % group)
        if SWEEP[s] != 0:
            continue
        if test60 and LH[s] != 0:
            continue
        a = ACODE[s]
        e = min(abs(TIMING[a] - length), abs(TIMING[a | 2] - length))
        if e < 500 and err_off < 500:
            n += 1
    return n


@njit(cache=True, nogil=True, _nrt=False)
def _end_sync(st):
    if st[S_LONGEST]:
        _add_history(st, st[S_FIRST_SYNC], st[S_LONGEST])
    p = (st[S_HPOS] + SYNC_HISTORY_LEN - 1) % SYNC_HISTORY_LEN
    ts = st[S_HIST + 2 * p]
    length = st[S_HIST + 2 * p + 1]
    want = (acode_of_length(length) & 5) if st[S_LEGACY] else -1
    for guess in range(1, LS_END):
        if SWEEP[guess] != 0:
            continue
        if want >= 0 and ACODE[guess] != want:
            continue
        guess_mod = ts - OFFS[guess]
        for k in range(2 if guess < LS_WAIT_B_ACODE0 else 1):
            test60 = k == 1
            if _inliers(st, guess_mod, test60) > SYNC_HISTORY_LEN - 1:
                st[S_MOD0] = guess_mod
                st[S_MOD0 + 1] = guess_mod
                st[S_SINGLE60] = 1 if test60 else 0
                return guess
    return 0


@njit(cache=True, nogil=True, _nrt=False)
def _attempt_find_state(st, ts, length):
    if LOWER_SYNC_TIME <= length <= UPPER_SYNC_TIME:
        if st[S_LONGEST]:
            a_ts = st[S_FIRST_SYNC]
            a_len = st[S_LONGEST]
        else:
            a_ts = 0
            a_len = 0
        # overlap of the running sync with this pulse, more than half the sync's length?
        if a_ts <= ts:
            x_ts, x_len, y_ts, y_len = a_ts, a_len, ts, length
        else:
            x_ts, x_len, y_ts, y_len = ts, length, a_ts, a_len
        x_end = x_ts + x_len
        if st[S_LEGACY]:
            overlap = x_end - y_ts if x_ts < y_ts and x_end > y_ts else 0
        elif x_end >= y_ts:
            overlap = min(y_ts + y_len, x_end) - y_ts
        else:
            overlap = 0
        overlaps = overlap > a_len // 2
        if not st[S_LAST_WAS_SYNC] or not overlaps:
            if st[S_LAST_WAS_SYNC]:
                new_state = _end_sync(st)
                if new_state:
                    return new_state
            st[S_FIRST_SYNC] = FAR
            st[S_LONGEST] = 0
        if ts < st[S_FIRST_SYNC]:
            st[S_FIRST_SYNC] = ts
        if length > st[S_LONGEST]:
            st[S_LONGEST] = length
        st[S_LAST_WAS_SYNC] = 1
    else:
        if st[S_LAST_WAS_SYNC]:
            new_state = _end_sync(st)
            if new_state:
                return new_state
        st[S_LAST_WAS_SYNC] = 0
    return 0


@njit(cache=True, nogil=True, _nrt=False)
def _bit(st, lh, bit, order, count, bits):
    if count <= 0:
        return
    if bit == -1:
        st[S_MISSED_BITS] += count
    k = st[S_NBITS]
    bits[B_LH, k] = lh
    bits[B_BIT, k] = bit
    bits[B_ORDER, k] = order
    bits[B_COUNT, k] = count
    st[S_NBITS] = k + 1
    st[S_SEEN + lh] = 1


@njit(cache=True, nogil=True, _nrt=False)
def _bits(st, s, new_state, lh, bit, order, gap, bits):
    """OOTX: unknown bits for the stations whose sync windows lie strictly between state ``s`` and
    ``new_state`` (within one cycle, plus the whole cycles a gap of ``gap`` ticks since the last
    pulse skipped), then this sync's bit (``lh`` -1: none, the window left was a sweep)."""
    end = LS_WAIT_B_ACODE0 if st[S_SINGLE60] else LS_END
    n = end - 1
    ns = 1 if new_state >= end else new_state
    k = (ns - s) % n
    if k == 0:
        k = n
    c0 = 0
    c1 = 0
    q = s
    for _ in range(k - 1):
        q = q + 1
        if q >= end:
            q = 1
        if SWEEP[q] == 0:
            if LH[q]:
                c1 += 1
            else:
                c0 += 1
    group = OFFS[end]
    span = (OFFS[ns] - OFFS[s]) % group
    if span == 0:
        span = group
    if gap > span + group // 2:
        cycles = (gap - span + group // 2) // group
        for q in range(1, end):
            if SWEEP[q] == 0:
                if LH[q]:
                    c1 += cycles
                else:
                    c0 += cycles
    if c0 and (st[S_SEEN] or lh == 0):
        _bit(st, _I64(0), _I64(-1), order, _I64(c0), bits)
    if c1 and (st[S_SEEN + 1] or lh == 1):
        _bit(st, _I64(1), _I64(-1), order, _I64(c1), bits)
    if lh >= 0:
        _bit(st, lh, bit, order, _I64(1), bits)
        if st[S_CONF] > 80:
            st[S_FLOWING] = 1


@njit(cache=True, nogil=True, _nrt=False)
def _lose(st, order, bits):
    """The lock is lost: every station's OOTX stream gets a BREAK (if bits flowed)."""
    if st[S_FLOWING]:
        for lh in range(2):
            if st[S_SEEN + lh]:
                _bit(st, _I64(lh), _I64(BREAK), order, _I64(1), bits)
    st[S_FLOWING] = 0
    _set_state(st, _I64(0))
    st[S_LOST] += 1


@njit(cache=True, nogil=True, _nrt=False)
def _change_state(st, new_state, order, gap, out_i, out_f, bits):
    """Leave the current window: a sync window re-anchors its station's cycle offset and gives its
    OOTX bit; a sweep window gives its hits' angles (and the unknown OOTX bits of the sync windows
    skipped after it).  ``gap``: ticks since the last pulse."""
    s = st[S_STATE]
    group = st[S_GROUP]
    n = st[S_NSENS]
    if SWEEP[s] == 0:
        if st[S_LONGEST] > 0:
            ts0 = st[S_FIRST_SYNC]
            length = st[S_LONGEST]
            _add_history(st, ts0, length)
            lh = LH[s]
            st[S_MOD0 + lh] = ts0 - OFFS[s]
            a = ACODE[s]
            if abs(TIMING[a | 2] - length) < abs(TIMING[a] - length):
                a |= 2
            if st[S_CONF] > 80:
                st[S_SYNCS] += 1
                _bits(st, s, new_state, lh, (a >> 1) & 1, order, gap, bits)
            elif st[S_FLOWING]:
                # not confident: the window still is that station's bit, unknown
                _bits(st, s, new_state, lh, _I64(-1), order, gap, bits)
        elif st[S_CONF] > 80 or st[S_FLOWING]:
            # a sync window without any pulse: that station's bit was missed
            _bits(st, s, new_state, LH[s], _I64(-1), order, gap, bits)
    else:
        if st[S_CONF] > 80 or st[S_FLOWING]:
            _bits(st, s, new_state, _I64(-1), _I64(0), order, gap, bits)
        lh = LH[s]
        total = 0
        cnt = 0
        touched = 0
        light_min = st[S_LIGHT_MIN]
        for i in range(n):
            v = st[S_SWEEP_LEN + i]
            if v > 0:
                touched += 1
                if v > light_min:
                    total += v
                    cnt += 1
        if cnt:
            if st[S_LEGACY]:
                minl = 10
            else:
                minl = (total + (cnt * 4) // 2) // (cnt * 4)
            maxl = 3 * ((total + cnt // 2) // cnt)
            base = st[S_MOD0 + lh]
            ref = OFFS[s - 1 - lh]
            emit = st[S_CONF] > 80
            axis = ACODE[s] & 1
            for i in range(n):
                length = st[S_SWEEP_LEN + i]
                if length <= 0:
                    continue
                if length < minl or length > maxl:
                    st[S_REJECTED_HITS] += 1
                    continue
                ts = st[S_SWEEP_LEN + n + i]
                tis = (ts + length // 2 - base) % group - ref
                if not emit:
                    st[S_REJECTED_HITS] += 1
                    continue
                if tis > 2 * TIMECENTER_TICKS:
                    st[S_LATE_HITS] += 1
                    continue
                st[S_ANGLES] += 1
                k = st[S_NOUT]
                out_i[O_LH, k] = lh
                out_i[O_SENSOR, k] = i
                out_i[O_AXIS, k] = axis
                out_i[O_TC, k] = ts
                out_i[O_LEN, k] = length
                out_i[O_ORDER, k] = order
                out_f[k] = (tis - TIMECENTER_TICKS) * ANGLE_PER_TICK
                st[S_NOUT] = k + 1
        else:
            st[S_REJECTED_HITS] += touched
    _set_state(st, new_state)


@njit(cache=True, nogil=True, _nrt=False)
def _unlocked(st, ts, length):
    if st[S_STAB] < STABILIZE_PULSES:
        st[S_STAB] += 1
        st[S_IGNORED] += 1
        return
    new_state = _attempt_find_state(st, ts, length)
    if new_state:
        st[S_CONF] = 0
        st[S_FAIL] = 0
        st[S_LOCKS] += 1
        _set_state(st, new_state)
    else:
        st[S_FAIL] += 1
    st[S_LAST_TS] = ts


@njit(cache=True, nogil=True, _nrt=False)
def _timeout(st, gap, order, bits):
    """More than a second without light: lose 10 confidence per second; True if lost."""
    penalty = gap // TICKS_PER_SECOND * 10
    if st[S_CONF] < penalty:
        _lose(st, order, bits)
        return True
    st[S_CONF] -= penalty
    return False


@njit(cache=True, nogil=True, _nrt=False)
def _pulse(st, ts, sensor, length, order, out_i, out_f, bits):
    """One pulse: start ``ts`` and ``length`` in ticks, ``sensor`` the model sensor index."""
    if sensor >= st[S_NSENS] or sensor < 0:
        st[S_BAD_SENSOR] += 1
        return
    if st[S_STATE] == 0:
        _unlocked(st, ts, length)
        return
    gap = ts - st[S_LAST_TS]
    if gap > TICKS_PER_SECOND or gap < 0:
        if gap < 0:
            st[S_OUT_OF_ORDER] += 1
            gap = -gap
        if gap > TICKS_PER_SECOND and _timeout(st, gap, order, bits):
            return
    st[S_LAST_TS] = ts
    off = (ts + (length >> 1) - st[S_BASE]) % st[S_GROUP]
    if off < st[S_LO] or off >= st[S_HI]:
        new_state = _find_by_offset(off)[0]
        if new_state != st[S_STATE]:
            _change_state(st, new_state, order, gap, out_i, out_f, bits)
    if st[S_IS_SWEEP]:
        k = S_SWEEP_LEN + sensor
        old = st[k]
        if old < length < st[S_SWEEP_MAX]:
            if length > 3000:
                # a sync-length pulse inside a sweep: the schedule may have slipped
                st[S_CONF] -= 1
                if st[S_CONF] < LOST_CONFIDENCE:
                    _lose(st, order, bits)
                    return
            st[k] = length
            st[k + st[S_NSENS]] = ts
        return
    if length < 400:
        return
    if length < st[S_ACC_LO] or length > st[S_ACC_HI]:
        st[S_SYNC_ERRORS] += 1
        if st[S_CONF] < 3:
            _lose(st, order, bits)
        st[S_CONF] -= 3
        return
    if st[S_CONF] < 100:
        st[S_CONF] += 1
    if ts < st[S_FIRST_SYNC]:
        st[S_FIRST_SYNC] = ts
    if length > st[S_LONGEST]:
        st[S_LONGEST] = length


# -- entry points --------------------------------------------------------------------------------
@njit(cache=True, nogil=True, _nrt=False)
def lh1_run(st, ts, sensor, length, order, start, out_i, out_f, bits):
    """Pulses ``start..`` of the columns (int64 arrays) until they end or the buffers are full;
    returns the index of the first pulse not processed."""
    st[S_NOUT] = 0
    st[S_NBITS] = 0
    n = ts.shape[0]
    cap = out_f.shape[0] - st[S_NSENS]
    capb = bits.shape[1] - BITS_PER_EVENT
    i = start
    while i < n:
        if st[S_NOUT] > cap or st[S_NBITS] > capb:
            break
        _pulse(st, ts[i], sensor[i], length[i], order[i], out_i, out_f, bits)
        i += 1
    return i


@njit(cache=True, nogil=True, _nrt=False)
def lh1_one(st, ts, sensor, length, out_i, out_f, bits):
    """One pulse (``order`` 0); returns ``angles << 8 | bits`` written."""
    st[S_NOUT] = 0
    st[S_NBITS] = 0
    _pulse(st, ts, sensor, length, _I64(0), out_i, out_f, bits)
    return (st[S_NOUT] << 8) | st[S_NBITS]
