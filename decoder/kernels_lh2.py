"""Compiled (numba) LH2 processing: sync and sweep events of one device to plane angles and OOTX bits.

This is the only implementation of the rules described in ``decoder.lh2_angles`` (libsurvive's
``survive_process_gen2.c``); :class:`decoder.lh2_angles.Lh2Processor` holds the state and calls
:func:`lh2_run` for whole columns (syncs and sweeps merged by ``order``, captures) and
:func:`lh2_one` for one event (live devices, ``push``).  Both go through :func:`_sync` /
:func:`_sweep`.

State (updated in place, so that consecutive calls continue exactly):

* ``si`` int64 ``(17, NI)``: row ``c`` < 16 is channel ``c`` (``I_*`` fields, then blocks of
  ``slots`` entries: ``HAS0``/``HAS1`` whether a sensor slot holds a hit on plane 0/1, ``T0``/``T1``
  its timecode, ``ORD0``/``ORD1`` the slots in the order they first got a hit (as the insertion
  order of a dict), ``ST0``/``ST1`` the snapshot taken at the last accepted sync (timecodes, in
  that order)); row 16 holds the ``G_*`` fields of the device.
* ``sf`` float64 ``(16, NF)``: ``F_*`` fields, then blocks ``A0``/``A1`` (last plane angle per slot)
  and ``SA0``/``SA1`` (the snapshot's angles, in order).

A sensor slot is the sensor index; the last slot holds sensor -1 (a hardware id missing from the
configuration's channel map).

Outputs go into caller-owned buffers, with cursors ``si[16, G_NOUT]`` / ``si[16, G_NBITS]``
(reset at the start of every call): ``out_i`` int64 ``(6, cap)`` with the rows ``O_*`` of
``decoder.kernels_lh1`` (``O_LH`` = channel, ``O_AXIS`` = plane, ``O_LEN`` = 0), ``out_f`` the
angle (radians); ``bits`` int64 ``(4, capb)`` OOTX bits ``(channel, bit, order, count)`` where
``count`` repeats the bit (the unknown bits of skipped rotations come as one entry); a restart after
more than 10 skipped rotations gives a ``BREAK`` entry (the rotations in between are not counted).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Every kernel here is compiled without numba's reference counting (``_nrt=False``: none of them
# allocates) and releases the GIL: numba otherwise pays two atomic operations for every array
# passed to a helper, per light event.
from decoder.kernels_lh1 import (
    _I64,
    B_BIT,
    B_COUNT,
    B_LH,
    B_ORDER,
    O_AXIS,
    O_LEN,
    O_LH,
    O_ORDER,
    O_SENSOR,
    O_TC,
)
from decoder.timecode import TICKS_PER_SECOND

ROTOR_HZ: tuple[float, ...] = (
    50.0521, 50.1567, 50.3673, 50.5796, 50.6864, 50.9014, 51.0096, 51.1182,
    51.2273, 51.6685, 52.2307, 52.6894, 52.9217, 53.2741, 53.7514, 54.1150,
)
"""Nominal rotor rate per channel, Hz."""

FREQ = np.array(ROTOR_HZ, np.float64)
# libsurvive keeps the nominal period as a uint32 (truncated) for the rotation counts
PRED = np.array([int(TICKS_PER_SECOND / f) for f in ROTOR_HZ], np.int64)

NCH = 16
PI = math.pi
TWO_PI = 2.0 * math.pi
PLANE0_OFFSET = 2.0 / 3.0 * math.pi
PLANE1_OFFSET = 4.0 / 3.0 * math.pi
BORDER_LO = PI * 0.9
BORDER_HI = PI * 1.1
VERY_LO = PI * 0.95
VERY_HI = PI * 1.05
RECENT_TICKS = TICKS_PER_SECOND // 2
SQRT1_2 = math.sqrt(0.5)
OUTLIER_CRITERION = 0.5
HALF_TICK_S = 0.5 / TICKS_PER_SECOND
MAX_SKIPPED = 10
BREAK = -2  # an OOTX "bit": the channel's stream lost its alignment (see decoder.kernels_ootx)

# -- channel rows of si ----------------------------------------------------------------------------
I_PRESENT = 0
I_SEQ = 1            # order of first appearance among the device's channels
I_LAST_SYNC = 2      # timecode of the last accepted sync, -1 = none
I_BETWEEN = 3        # measured interval of the last two accepted syncs, 0 = none
I_SYNCS = 4
I_BAD_SYNCS = 5
I_SKIPPED = 6
I_RESETS = 7
I_SWEEPS = 8
I_ANGLES = 9
I_STALE = 10
I_NO_SYNC = 11
I_AMBIGUOUS = 12
I_SNAP_TC = 13       # timecode of the snapshot, -1 = none
I_CENTER_TC = 14     # snapshot timecode the cached centres belong to
I_N0 = 15            # slots with a hit, per plane
I_N1 = 16
I_SN0 = 17           # entries of the snapshot, per plane
I_SN1 = 18
I_BLOCKS = 20
B_HAS0, B_HAS1, B_T0, B_T1, B_ORD0, B_ORD1, B_ST0, B_ST1 = range(8)
# -- device row (16) of si ---------------------------------------------------------------------------
G_BAD_CHANNEL = 0
G_REJECTED = 1       # sweeps of a sensor outside -1..limit-1
G_NSEEN = 2          # channels seen
G_LIMIT = 3          # sensors 0..limit-1 are accepted (and -1)
G_SLOTS = 4
G_NOUT = 5
G_NBITS = 6
# -- float fields ----------------------------------------------------------------------------------
F_FREQ = 0
F_PER_ROT = 1        # rotor period in use, seconds
F_C0 = 2             # cached plane centres
F_C1 = 3
F_BLOCKS = 4
BF_A0, BF_A1, BF_SA0, BF_SA1 = range(4)

COUNTERS = {
    "syncs": I_SYNCS, "bad_syncs": I_BAD_SYNCS, "skipped_syncs": I_SKIPPED, "sync_resets": I_RESETS,
    "sweeps": I_SWEEPS, "angles": I_ANGLES, "stale_sweeps": I_STALE, "no_sync_sweeps": I_NO_SYNC,
    "ambiguous_sweeps": I_AMBIGUOUS,
}


def new_state(limit: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Fresh ``(si, sf)`` for a device accepting sensors -1..limit-1 (no channel seen yet)."""
    limit = max(int(limit), 0)
    slots = max(limit, 32) + 1
    si = np.zeros((NCH + 1, I_BLOCKS + 8 * slots), np.int64)
    sf = np.zeros((NCH, F_BLOCKS + 4 * slots), np.float64)
    si[NCH, G_LIMIT] = limit
    si[NCH, G_SLOTS] = slots
    return si, sf


@njit(cache=True, nogil=True, _nrt=False)
def _channel(si, sf, ch):
    """Channel ``ch``'s row, created on first use; -1 (counted) for a channel outside 0..15."""
    if ch < 0 or ch >= NCH:
        si[NCH, G_BAD_CHANNEL] += 1
        return -1
    if si[ch, I_PRESENT] == 0:
        si[ch, I_PRESENT] = 1
        si[ch, I_SEQ] = si[NCH, G_NSEEN]
        si[NCH, G_NSEEN] += 1
        si[ch, I_LAST_SYNC] = -1
        si[ch, I_SNAP_TC] = -1
        si[ch, I_CENTER_TC] = -2
        sf[ch, F_FREQ] = FREQ[ch]
        sf[ch, F_PER_ROT] = 1.0 / FREQ[ch]
        sf[ch, F_C0] = np.nan
        sf[ch, F_C1] = np.nan
    return ch


@njit(cache=True, nogil=True, _nrt=False)
def _bit(si, ch, bit, order, count, bits):
    k = si[NCH, G_NBITS]
    bits[B_LH, k] = ch
    bits[B_BIT, k] = bit
    bits[B_ORDER, k] = order
    bits[B_COUNT, k] = count
    si[NCH, G_NBITS] = k + 1


@njit(cache=True, nogil=True, _nrt=False)
def _sync(si, sf, tc, channel, ootx_bit, order, bits):
    ch = _channel(si, sf, channel)
    if ch < 0:
        return
    last = si[ch, I_LAST_SYNC]
    if last >= 0:
        delta = tc - last
        if delta < 0:
            delta = -delta
        pred = PRED[ch]
        skipped = (delta + (pred >> 1)) // pred - 1
        delta -= pred * skipped
        if delta > 0:
            err = abs(TICKS_PER_SECOND / delta - sf[ch, F_FREQ])
        else:
            err = np.inf
        if err > 1.0:
            if skipped > MAX_SKIPPED:
                si[ch, I_LAST_SYNC] = -1
                si[ch, I_RESETS] += 1
                # the rotations until the next accepted sync are not counted: OOTX alignment lost
                _bit(si, ch, _I64(BREAK), order, _I64(1), bits)
            si[ch, I_BAD_SYNCS] += 1
            return
        if skipped > 0:
            si[ch, I_SKIPPED] += skipped
            _bit(si, ch, _I64(-1), order, skipped, bits)
        si[ch, I_BETWEEN] = delta
        sf[ch, F_PER_ROT] = 1.0 / (TICKS_PER_SECOND / delta)  # err <= 1 Hz: the measured period
    si[ch, I_SYNCS] += 1
    si[ch, I_LAST_SYNC] = tc
    _bit(si, ch, _I64(1) if ootx_bit else _I64(0), order, _I64(1), bits)
    # the plane decision near the middle uses the hits as they are now
    slots = si[NCH, G_SLOTS]
    for plane in range(2):
        n = si[ch, I_N0 + plane]
        si[ch, I_SN0 + plane] = n
        ordb = I_BLOCKS + (B_ORD0 + plane) * slots
        tb = I_BLOCKS + (B_T0 + plane) * slots
        stb = I_BLOCKS + (B_ST0 + plane) * slots
        ab = F_BLOCKS + (BF_A0 + plane) * slots
        sab = F_BLOCKS + (BF_SA0 + plane) * slots
        for k in range(n):
            slot = si[ch, ordb + k]
            si[ch, stb + k] = si[ch, tb + slot]
            sf[ch, sab + k] = sf[ch, ab + slot]
    si[ch, I_SNAP_TC] = tc


@njit(cache=True, nogil=True, _nrt=False)
def _is_outlier(v, mean, dev, n):
    """Chauvenet's criterion as libsurvive applies it (deviation less the point's own pull)."""
    d = abs(v - mean)
    sigma = dev - d / n
    if sigma == 0.0:
        x = np.inf if d > 0.0 else np.nan
    else:
        x = d / sigma
    crit = math.erfc(x * SQRT1_2) * n
    return crit < OUTLIER_CRITERION


@njit(cache=True, nogil=True, _nrt=False)
def centers(si, sf, ch):
    """Mean plane angle per plane (radians) over every sensor's last angle in the 0.5 s before the
    last accepted sync, with one Chauvenet outlier pass (criterion 0.5) against the first mean and
    deviation, as libsurvive's ``SurviveSensorActivations_add_sync``; 0.0 for a plane without
    recent hits, NaN before the first sync.  Cached per snapshot."""
    tc = si[ch, I_SNAP_TC]
    if si[ch, I_CENTER_TC] == tc:
        return sf[ch, F_C0], sf[ch, F_C1]
    slots = si[NCH, G_SLOTS]
    for plane in range(2):
        if tc < 0:
            sf[ch, F_C0 + plane] = np.nan
            continue
        m = si[ch, I_SN0 + plane]
        stb = I_BLOCKS + (B_ST0 + plane) * slots
        sab = F_BLOCKS + (BF_SA0 + plane) * slots
        n = 0
        s1 = 0.0
        s2 = 0.0
        for k in range(m):
            dt = tc - si[ch, stb + k]
            if 0 <= dt < RECENT_TICKS:
                v = sf[ch, sab + k]
                n += 1
                s1 += v
                s2 += v * v
        if n == 0:
            sf[ch, F_C0 + plane] = 0.0
            continue
        mean = s1 / n
        var = (s2 - s1 * s1 / n) / n
        dev = math.sqrt(var) if var >= 0.0 else np.nan
        if dev != 0.0:
            kn = 0
            ks = 0.0
            for k in range(m):
                dt = tc - si[ch, stb + k]
                if 0 <= dt < RECENT_TICKS:
                    v = sf[ch, sab + k]
                    if not _is_outlier(v, mean, dev, n):
                        kn += 1
                        ks += v
            if kn and kn != n:
                mean = ks / kn
        sf[ch, F_C0 + plane] = mean
    si[ch, I_CENTER_TC] = tc
    return sf[ch, F_C0], sf[ch, F_C1]


@njit(cache=True, nogil=True, _nrt=False)
def _border_plane(si, sf, ch, angle):
    """Plane of a hit whose rotor angle is within 10 % of pi (-1: undecidable, dropped)."""
    plane = 1 if angle > PI else 0
    if VERY_LO < angle < VERY_HI:
        plane = -1
    c0, c1 = centers(si, sf, ch)
    e0 = abs(angle - PLANE0_OFFSET - c0)
    e1 = abs(angle - PLANE1_OFFSET - c1)
    if e0 != e0:
        e0 = 1.0
    if e1 != e1:
        e1 = 1.0
    if e0 <= 0.1 or e1 <= 0.1:
        plane = 1 if e1 < e0 else 0
    return plane


@njit(cache=True, nogil=True, _nrt=False)
def _sweep(si, sf, tc, channel, sensor, half, order, out_i, out_f):
    if sensor >= si[NCH, G_LIMIT] or sensor < -1:
        si[NCH, G_REJECTED] += 1
        return
    ch = _channel(si, sf, channel)
    if ch < 0:
        return
    si[ch, I_SWEEPS] += 1
    last = si[ch, I_LAST_SYNC]
    if last < 0:
        si[ch, I_NO_SYNC] += 1
        return
    delta = tc - last
    if delta < 0:
        delta = -delta
    t_s = delta / TICKS_PER_SECOND
    if half:
        t_s += HALF_TICK_S
    rotations = delta // PRED[ch]
    per_rot = sf[ch, F_PER_ROT]
    if rotations:
        if rotations > MAX_SKIPPED:
            si[ch, I_STALE] += 1
            return
        t_s -= per_rot * rotations
    angle = t_s / per_rot * TWO_PI
    if angle > BORDER_LO and angle < BORDER_HI:
        plane = _border_plane(si, sf, ch, angle)
        if plane < 0:
            si[ch, I_AMBIGUOUS] += 1
            return
    else:
        plane = 1 if angle > PI else 0
    out = angle - (PLANE1_OFFSET if plane else PLANE0_OFFSET)
    slots = si[NCH, G_SLOTS]
    slot = sensor if sensor >= 0 else slots - 1
    hb = I_BLOCKS + (B_HAS0 + plane) * slots
    if si[ch, hb + slot] == 0:
        si[ch, hb + slot] = 1
        n = si[ch, I_N0 + plane]
        si[ch, I_BLOCKS + (B_ORD0 + plane) * slots + n] = slot
        si[ch, I_N0 + plane] = n + 1
    si[ch, I_BLOCKS + (B_T0 + plane) * slots + slot] = tc
    sf[ch, F_BLOCKS + (BF_A0 + plane) * slots + slot] = out
    si[ch, I_ANGLES] += 1
    k = si[NCH, G_NOUT]
    out_i[O_LH, k] = ch
    out_i[O_SENSOR, k] = sensor
    out_i[O_AXIS, k] = plane
    out_i[O_TC, k] = tc
    out_i[O_LEN, k] = 0
    out_i[O_ORDER, k] = order
    out_f[k] = out
    si[NCH, G_NOUT] = k + 1


# -- entry points --------------------------------------------------------------------------------
@njit(cache=True, nogil=True, _nrt=False)
def lh2_run(si, sf, y_tc, y_ch, y_bit, y_ord, w_tc, w_ch, w_sensor, w_half, w_ord, i, j,
            out_i, out_f, bits):
    """Syncs ``i..`` (``y_*``) and sweeps ``j..`` (``w_*``) merged by ``order`` (a sync first on
    equal order), until both end or the buffers are full; returns the next ``(i, j)``."""
    si[NCH, G_NOUT] = 0
    si[NCH, G_NBITS] = 0
    ny = y_tc.shape[0]
    nw = w_tc.shape[0]
    cap = out_f.shape[0] - 1
    capb = bits.shape[1] - 2
    while i < ny or j < nw:
        if si[NCH, G_NOUT] > cap or si[NCH, G_NBITS] > capb:
            break
        if j >= nw or (i < ny and y_ord[i] <= w_ord[j]):
            _sync(si, sf, y_tc[i], y_ch[i], y_bit[i], y_ord[i], bits)
            i += 1
        else:
            _sweep(si, sf, w_tc[j], w_ch[j], w_sensor[j], w_half[j], w_ord[j], out_i, out_f)
            j += 1
    return i, j


@njit(cache=True, nogil=True, _nrt=False)
def lh2_one(si, sf, kind, tc, channel, x, half, out_i, out_f, bits):
    """One event (``order`` 0): ``kind`` 0 = sync (``x`` the OOTX bit), 1 = sweep (``x`` the
    sensor, ``half`` the half-clock flag).  Returns ``(angles << 8 | bits written, plane, angle)``
    (the plane and angle of the sweep's output, if any: the other fields are the event's)."""
    si[NCH, G_NOUT] = 0
    si[NCH, G_NBITS] = 0
    if kind == 0:
        _sync(si, sf, tc, channel, x, _I64(0), bits)
    else:
        _sweep(si, sf, tc, channel, x, half, _I64(0), out_i, out_f)
    n = si[NCH, G_NOUT]
    if n:
        return (n << 8) | si[NCH, G_NBITS], out_i[O_AXIS, 0], out_f[0]
    return si[NCH, G_NBITS], 0, 0.0
