"""Compiled (numba) inner loops of the USB report layer: whole runs of one device's interrupt
reports in, columns of IMU samples, LH1 pulses, LH2 syncs/sweeps and LFSR words out.

These are the only implementation of the report layouts (``decoder.wired`` documents the wired
ones, ``decoder.raw0`` and ``decoder.raw1`` the two light encodings); ``decoder.device_decoder``
calls them for captures (thousands of reports per call) and for live devices (one report per call)
alike.

Inputs: ``buf`` (uint8) holds the reports; report ``i`` is ``buf[off[i] : off[i] + ln[i]]`` and
``order[i]`` its capture-order key (frame index << 8).  ``st`` is the device's int64 state vector
(layout: the ``S_*`` constants), updated in place so that consecutive calls continue exactly.
Outputs are trimmed arrays; ``order`` of an output row = its report's key + its position among the
report's outputs.  Malformed reports are skipped and listed in ``err`` as (report index, code).

Watchman RF packets (reports 0x23 / 0x24 of the RF dongles): a report 0x23 holds one 29-byte
packet at offset 1, 0x24 two (offsets 1 and 30).  A packet is ``p0 = time MSB, p1 = size (counts
p2), p2 = time LSB`` then the payload ``p[3 : 3 + size - 1]``; ``time16 = p0 << 8 | p2`` is bits
16..31 of the device clock.  Two payload framings exist (``st[S_RF_V2]``, chosen by
``decoder.device_decoder``):

* **v1** (libsurvive's ``read_event``): a first byte with top bits 111 is an event, anything else
  light data.  Event flag 0x10 = input (bits 2..0 = trigger, motion, button present; all zero = a
  "gen two" event 0xA1 from Knuckles: touch byte, four finger proximities, grip and pad force),
  0x08 = a 13-byte IMU block follows; a status event (0x10 clear) with bit 0 carries a battery byte
  (bit 7 charging, bits 0-6 of 127) and may be followed by another event.  The rest is raw0 light.
* **v2**: flags ``0bIMPL xxxx``: 0x80 IMU block, 0x40 metadata (marker 0x80 + battery, 0x20 + 1
  byte, 0x30 + 2 bytes), 0x20 input (an input-flags byte, then the v1 input layout), 0x10 light
  (raw0 or raw1 by mode).  0xE2 alone is a heartbeat.

IMU block: u8 time LSB + 6 x int16; its time is ``time16 << 16 | lsb << 8``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from decoder import gen_detect as G
from decoder.timecode import _extend_one, place24

# Helpers that allocate nothing are compiled without numba's reference counting (``_nrt=False``):
# numba otherwise pays two atomic operations for every array passed to a helper, per report.

# -- state vector layout -----------------------------------------------------------------------
S_IMU_SEQ = 0  # last accepted IMU sequence byte (libsurvive starts at 0)
S_LAST_IMU32 = 1  # last IMU time, 32 bits: the reference of 24-bit light times
S_IMU_SEEN = 2
S_LAST_LIGHT32 = 3  # last light time, 32 bits (-1 none): reference when no IMU is known yet
S_IMU64 = 4  # 64-bit extender of IMU times (-1 before the first)
S_LIGHT64 = 5  # 64-bit extender of light times
S_MODE = 6  # 0 raw0 (LH1 pulses), 1 raw1 (LH2 words)
S_MODE_FROM_HOST = 7
S_RF_V2 = 16  # RF framing: 1 = v2
S_CNT_GEN_DETECT = 20  # pulses seen while detecting the generation (not emitted)
S_CNT_LH2_DROPPED = 21  # raw0 pulses of switchable devices dropped in an LH2 room
S_GEN_BASE = 32  # the generation detector's slots (decoder.gen_detect: G_* from here)
S_GEN = S_GEN_BASE + G.G_GEN  # -1 unknown, 1 LH1, 2 LH2
STATE_SIZE = S_GEN_BASE + G.STATE_SIZE

# -- endpoint roles (decoder.devices.EndpointRole as ints) -------------------------------------
ROLE_NONE = 0
ROLE_IMU = 1
ROLE_LIGHT = 2
ROLE_BUTTONS = 3
ROLE_RF = 4
ROLE_MAINBOARD = 5

# -- error codes -------------------------------------------------------------------------------
E_IMU_SHORT = 1
E_LIGHT_SHORT = 2
E_RAW1_LENGTH = 3
E_RAW1_NO_CHANNEL = 4
E_LFSR_SHORT = 5
E_UNKNOWN_IMU_EP = 6
E_UNKNOWN_LIGHT_EP = 7
E_UNKNOWN_RF = 8
E_RF_SHORT = 9
E_RF_PACKET = 10
E_WM_CUT = 11
E_WM_STATUS = 12
E_WM_GEN2 = 13
E_WM_META = 14
E_RAW0 = 15
ERROR_TEXT = {
    E_IMU_SHORT: "IMU report shorter than 52 bytes",
    E_LIGHT_SHORT: "lightcap report too short",
    E_RAW1_LENGTH: "raw1 report length byte exceeds the report",
    E_RAW1_NO_CHANNEL: "raw1 word without a channel marker",
    E_LFSR_SHORT: "LFSR report too short",
    E_UNKNOWN_IMU_EP: "unknown report on the IMU endpoint",
    E_UNKNOWN_LIGHT_EP: "unknown report on the light endpoint",
    E_UNKNOWN_RF: "unknown RF report",
    E_RF_SHORT: "RF report shorter than its packets",
    E_RF_PACKET: "watchman packet size byte does not fit the packet",
    E_WM_CUT: "watchman payload cut short",
    E_WM_STATUS: "unknown watchman status event",
    E_WM_GEN2: "unknown gen-two input event",
    E_WM_META: "unknown watchman metadata marker",
    E_RAW0: "raw0 light block does not parse",
}
UNKNOWN_CODES = (E_UNKNOWN_IMU_EP, E_UNKNOWN_LIGHT_EP, E_UNKNOWN_RF)

# misc rows (RF input / battery): columns of the ``misc`` output
M_ORDER, M_TYPE, M_BUTTONS, M_TRIGGER, M_PADX, M_PADY, M_TOUCH, M_F0, M_F1, M_F2, M_F3, M_GRIP, M_PADF, M_FLAGS = \
    range(14)
MISC_COLS = 14
MISC_INPUT = 1
MISC_BATTERY = 2
MISC_DISCONNECT = 3
# M_FLAGS bits: which input fields are present
F_BUTTONS, F_TRIGGER, F_PAD, F_KNUCKLES = 1, 2, 4, 8

_2_23 = 1 << 23
_2_24 = 1 << 24
_2_31 = 1 << 31
_2_32 = 1 << 32
_M32 = 0xFFFFFFFF


def new_state() -> np.ndarray:
    st = np.zeros(STATE_SIZE, np.int64)
    st[S_LAST_LIGHT32] = -1
    st[S_IMU64] = -1
    st[S_LIGHT64] = -1
    G.reset(st, S_GEN_BASE)
    return st


@njit(cache=True, nogil=True, _nrt=False)
def _u16(b, i):
    return np.int64(b[i]) | (np.int64(b[i + 1]) << 8)


@njit(cache=True, nogil=True, _nrt=False)
def _i16(b, i):
    v = _u16(b, i)
    return v - 65536 if v >= 32768 else v


@njit(cache=True, nogil=True, _nrt=False)
def _u32(b, i):
    return (np.int64(b[i]) | (np.int64(b[i + 1]) << 8) | (np.int64(b[i + 2]) << 16)
            | (np.int64(b[i + 3]) << 24))


@njit(cache=True, nogil=True, _nrt=False)
def _ext64(st, slot, t32):
    """Extend a 32-bit time to 64 bits against the stream's last value (stored in st[slot]): the
    rule of ``decoder.timecode``."""
    t = _extend_one(st[slot], t32)
    st[slot] = t
    return t


@njit(cache=True, nogil=True, _nrt=False)
def _light_ref(st):
    if st[S_IMU_SEEN]:
        return st[S_LAST_IMU32]
    return st[S_LAST_LIGHT32]


@njit(cache=True, nogil=True, _nrt=False)
def _err(err, ne, i, code):
    """Record that report ``i`` was skipped with ``code``; returns the new error count."""
    err[ne, 0] = i
    err[ne, 1] = code
    return ne + 1


@njit(cache=True, nogil=True, _nrt=False)
def _emit_pulse(st, switchable, hw, start32, length, key, p_tc, p_hw, p_len, p_ord, np_):
    t64 = _ext64(st, S_LIGHT64, start32)
    gen = st[S_GEN]
    if gen == G.UNKNOWN:
        G.push(st, S_GEN_BASE, hw, t64, length)
        st[S_CNT_GEN_DETECT] += 1
        return np_
    if gen == G.LH2 and switchable:
        st[S_CNT_LH2_DROPPED] += 1
        return np_
    p_tc[np_] = t64
    p_hw[np_] = hw
    p_len[np_] = length
    p_ord[np_] = key
    return np_ + 1


@njit(cache=True, nogil=True, _nrt=False)
def _raw1_block(buf, a, b, st, key0, s_tc, s_ch, s_ootx, s_gen, s_ord, ns,
                w_tc, w_ch, w_hw, w_half, w_ord, nw):
    """Parse raw1 bytes buf[a:b]; returns (ns, nw, ok)."""
    channel = -1
    i = a
    k = 0
    ref = _light_ref(st)
    if st[S_GEN] == G.UNKNOWN:  # raw1 words come from LH2 stations only
        st[S_GEN] = G.LH2
    while i < b:
        c = buf[i]
        if c & 1:
            if c & 0x0A:
                break
            channel = c >> 4
            i += 1
            continue
        if i + 4 > b:
            break
        if channel < 0:
            return ns, nw, False
        w = _u32(buf, i)
        if w & 2:
            t32 = place24((w >> 3) & 0xFFFFFF, ref)
            st[S_LAST_LIGHT32] = t32
            w_tc[nw] = _ext64(st, S_LIGHT64, t32)
            w_ch[nw] = channel
            w_hw[nw] = w >> 27
            w_half[nw] = (w >> 2) & 1
            w_ord[nw] = key0 + k
            nw += 1
        else:
            t32 = place24((w >> 2) & 0xFFFFFF, ref)
            st[S_LAST_LIGHT32] = t32
            s_tc[ns] = _ext64(st, S_LIGHT64, t32)
            s_ch[ns] = channel
            s_ootx[ns] = (w >> 26) & 1
            s_gen[ns] = (w >> 27) & 1
            s_ord[ns] = key0 + k
            ns += 1
        k += 1
        i += 4
    return ns, nw, True


@njit(cache=True, nogil=True)
def raw0_pulses(buf, a, b, time_msb, ref, out):
    """Pulses of the raw0 light block buf[a:b] into out[(k, 3)] rows (hw, start32, length), in
    ascending start; returns k, or a negative libsurvive fault code."""
    n = b - a
    if n <= 3:
        return 0
    end24 = np.int64(buf[b - 3]) | (np.int64(buf[b - 2]) << 8) | (np.int64(buf[b - 1]) << 16)
    t = (np.int64(time_msb & 0xFF) << 24) | end24
    # the packet's time MSB may be a step off the 24-bit end time: place the end within 2**23 of the
    # reference (the last IMU time), in 32-bit modular arithmetic (the clock wraps every 89.5 s)
    d = (t - ref) & _M32
    if d >= _2_31:
        d -= _2_32
    if d > _2_23:
        t -= _2_24
    elif d < -_2_23:
        t += _2_24
    t &= _M32
    times = np.empty(17, np.int64)
    times[0] = t
    nt = 1
    ids = a
    p = b - 4
    while ids + ((nt - 1) >> 1) < p:
        start_p = p
        delta = np.int64(0)
        ok = False
        while True:
            c = buf[p]
            delta = (delta << 7) | (c & 0x7F)
            p -= 1
            if c & 0x80:
                ok = True
                break
            if ids + ((nt - 1) >> 1) > p:
                p = start_p
                break
        if not ok:
            break
        if nt >= 16:
            return -8
        t -= delta
        times[nt] = t
        nt += 1
    k = nt - 1
    if k % 2 == 0 and k > 0:
        nt -= 1
        k -= 1
        p += 1
        while not (buf[p] & 0x80):
            p += 1
    if k == 0:
        return 0
    n_events = (k + 1) >> 1
    if p - ids + 1 > n_events:
        ids = p - (k >> 1)
    used = np.zeros(17, np.bool_)
    si_of = np.empty(8, np.int64)
    ti = -1
    for i in range(n_events):
        sb = buf[ids + i]
        ti += 1
        while ti < nt and used[ti]:
            ti += 1
        if ti >= nt:
            return -2
        si = ti + (sb & 7) + 1
        if si >= nt or used[si]:
            return -4
        used[si] = True
        length = times[ti] - times[si]
        if length < 0 or length > 0xFFFF:
            return -6
        out[i, 0] = (sb >> 3) & 0x1F
        out[i, 1] = times[si] & _M32
        out[i, 2] = length
        si_of[i] = si
    # ascending start time = descending time index
    for i in range(1, n_events):
        j = i
        while j > 0 and si_of[j - 1] < si_of[j]:
            for c in range(3):
                tmp = out[j - 1, c]
                out[j - 1, c] = out[j, c]
                out[j, c] = tmp
            tmp2 = si_of[j - 1]
            si_of[j - 1] = si_of[j]
            si_of[j] = tmp2
            j -= 1
    return n_events


@njit(cache=True, nogil=True, _nrt=False)
def _imu_sample(st, buf, o, tc32, raw_out, row):
    for c in range(6):
        raw_out[row, c] = _i16(buf, o + 2 * c)
    st[S_LAST_IMU32] = tc32
    st[S_IMU_SEEN] = 1
    return _ext64(st, S_IMU64, tc32)


@njit(cache=True, nogil=True, _nrt=False)
def _rf_imu(st, buf, q, time16, imu_tc, imu_raw, imu_seq, imu_ord, ni, key):
    """The 13-byte RF IMU block at ``q`` (time LSB + 6 x int16) as output row ``ni``; returns ni + 1."""
    t32 = ((time16 << 16) | (np.int64(buf[q]) << 8)) & _M32
    imu_tc[ni] = _imu_sample(st, buf, q + 1, t32, imu_raw, ni)
    imu_seq[ni] = -1
    imu_ord[ni] = key
    return ni + 1


@njit(cache=True, nogil=True)
def decode_reports(buf, off, ln, role, order, st, switchable_0x25):
    """Decode one device's interrupt reports (wired IMU/light endpoints and RF dongles).

    Returns (imu_tc, imu_raw, imu_seq, imu_ord, p_tc, p_hw, p_len, p_ord, s_tc, s_ch, s_ootx,
    s_gen, s_ord, w_tc, w_ch, w_hw, w_half, w_ord, l_rows, misc, err).
    """
    n = len(off)
    imu_tc = np.empty(6 * n + 1, np.int64)
    imu_raw = np.empty((6 * n + 1, 6), np.int16)
    imu_seq = np.empty(6 * n + 1, np.int16)
    imu_ord = np.empty(6 * n + 1, np.int64)
    p_tc = np.empty(16 * n + 1, np.int64)
    p_hw = np.empty(16 * n + 1, np.int16)
    p_len = np.empty(16 * n + 1, np.int32)
    p_ord = np.empty(16 * n + 1, np.int64)
    s_tc = np.empty(16 * n + 1, np.int64)
    s_ch = np.empty(16 * n + 1, np.int16)
    s_ootx = np.empty(16 * n + 1, np.int16)
    s_gen = np.empty(16 * n + 1, np.int16)
    s_ord = np.empty(16 * n + 1, np.int64)
    w_tc = np.empty(16 * n + 1, np.int64)
    w_ch = np.empty(16 * n + 1, np.int16)
    w_hw = np.empty(16 * n + 1, np.int16)
    w_half = np.empty(16 * n + 1, np.int16)
    w_ord = np.empty(16 * n + 1, np.int64)
    l_rows = np.empty((4 * n + 1, 7), np.int64)  # LFSR: order, tc64, hw, flag, data, mask, _
    misc = np.zeros((4 * n + 1, MISC_COLS), np.int64)
    err = np.empty((2 * n + 1, 2), np.int64)
    ni = 0
    np_ = 0
    ns = 0
    nw = 0
    nl = 0
    nm = 0
    ne = 0
    r0 = np.empty((8, 3), np.int64)
    for i in range(n):
        o = off[i]
        L = ln[i]
        key = order[i]
        if L < 1:
            continue
        rid = buf[o]
        ro = role[i]
        if ro == ROLE_IMU:
            if rid != 0x20:
                ne = _err(err, ne, i, E_UNKNOWN_IMU_EP)
                continue
            if L < 52:
                ne = _err(err, ne, i, E_IMU_SHORT)
                continue
            k = 0
            for s in range(3):
                so = o + 1 + 17 * s
                seq = np.int64(buf[so + 16])
                d = (seq - st[S_IMU_SEQ]) & 0xFF
                if d == 0 or d >= 128:
                    continue
                st[S_IMU_SEQ] = seq
                imu_tc[ni] = _imu_sample(st, buf, so, _u32(buf, so + 12), imu_raw, ni)
                imu_seq[ni] = seq
                imu_ord[ni] = key + k
                k += 1
                ni += 1
        elif ro == ROLE_LIGHT:
            if rid == 0x25 or rid == 0x21:
                if (rid == 0x25 and L < 64) or (rid == 0x21 and L < 57):
                    ne = _err(err, ne, i, E_LIGHT_SHORT)
                    continue
                if not st[S_MODE_FROM_HOST]:
                    st[S_MODE] = 0
                # 0x25: 9 x {u8 sensor, u16 length, u32 start}; 0x21: 7 x {u16 sensor, u16 length, u32 start}
                if rid == 0x25:
                    n_e, stride, len_at, start_at, switchable = 9, 7, 1, 3, switchable_0x25
                else:
                    n_e, stride, len_at, start_at, switchable = 7, 8, 2, 4, False
                for e in range(n_e):
                    eo = o + 1 + stride * e
                    sensor = buf[eo]
                    if sensor > 0xFD:
                        continue
                    np_ = _emit_pulse(st, switchable, sensor, _u32(buf, eo + start_at), _u16(buf, eo + len_at),
                                      key + e, p_tc, p_hw, p_len, p_ord, np_)
            elif rid == 0x28:
                if L < 2 or buf[o + 1] > L - 2:
                    ne = _err(err, ne, i, E_RAW1_LENGTH)
                    continue
                if not st[S_MODE_FROM_HOST]:
                    st[S_MODE] = 1
                ns, nw, ok = _raw1_block(buf, o + 2, o + 2 + buf[o + 1], st, key, s_tc, s_ch, s_ootx, s_gen,
                                         s_ord, ns, w_tc, w_ch, w_hw, w_half, w_ord, nw)
                if not ok:
                    ne = _err(err, ne, i, E_RAW1_NO_CHANNEL)
            elif rid == 0x27:
                if L < 14:
                    ne = _err(err, ne, i, E_LFSR_SHORT)
                    continue
                for e in range(min(4, (L - 1) // 13)):
                    eo = o + 1 + 13 * e
                    code = buf[eo]
                    if code == 0xFF:
                        break
                    l_rows[nl, 0] = key + e
                    l_rows[nl, 1] = _ext64(st, S_LIGHT64, _u32(buf, eo + 1))
                    l_rows[nl, 2] = code & 0x7F
                    l_rows[nl, 3] = code >> 7
                    l_rows[nl, 4] = _u32(buf, eo + 5)
                    l_rows[nl, 5] = _u32(buf, eo + 9)
                    nl += 1
            else:
                ne = _err(err, ne, i, E_UNKNOWN_LIGHT_EP)
        elif ro == ROLE_RF:
            if rid == 0x26:
                misc[nm, M_ORDER] = key
                misc[nm, M_TYPE] = MISC_DISCONNECT
                nm += 1
                continue
            if rid != 0x23 and rid != 0x24:
                ne = _err(err, ne, i, E_UNKNOWN_RF)
                continue
            npk = 1 if rid == 0x23 else 2
            if L < 1 + 29 * (npk - 1) + 3:
                ne = _err(err, ne, i, E_RF_SHORT)
                continue
            k = 0
            for pk in range(npk):
                po = o + 1 + 29 * pk
                pend = min(po + 29, o + L)
                if pend - po < 3:
                    ne = _err(err, ne, i, E_RF_SHORT)
                    break
                size = buf[po + 1]
                if size == 0 or po + 2 + size > pend:
                    ne = _err(err, ne, i, E_RF_PACKET)
                    continue
                time16 = (np.int64(buf[po]) << 8) | buf[po + 2]
                a = po + 3
                b = po + 2 + size
                code = 0
                light_a = -1
                if st[S_RF_V2]:
                    # -- v2 framing ------------------------------------------------------------
                    if a < b:
                        flags = buf[a]
                        q = a + 1
                        if flags != 0xE2:
                            if flags & 0x80:
                                if q + 13 > b:
                                    code = E_WM_CUT
                                else:
                                    ni = _rf_imu(st, buf, q, time16, imu_tc, imu_raw, imu_seq, imu_ord, ni, key + k)
                                    k += 1
                                    q += 13
                            if code == 0 and flags & 0x40:
                                if q >= b:
                                    code = E_WM_CUT
                                else:
                                    marker = buf[q]
                                    q += 1
                                    if marker == 0x80:
                                        if q >= b:
                                            code = E_WM_CUT
                                        else:
                                            misc[nm, M_ORDER] = key + k
                                            misc[nm, M_TYPE] = MISC_BATTERY
                                            misc[nm, M_BUTTONS] = buf[q]
                                            nm += 1
                                            k += 1
                                            q += 1
                                    elif marker == 0x20:
                                        q += 1
                                    elif marker == 0x30:
                                        q += 2
                                    else:
                                        code = E_WM_META
                            if code == 0 and flags & 0x20:
                                if q >= b:
                                    code = E_WM_CUT
                                else:
                                    iflags = buf[q]
                                    q, code, nm = _rf_input(buf, q + 1, b, iflags, misc, nm, key + k)
                                    k += 16  # room for the button events the input turns into
                            if code == 0 and flags & 0x10 and q < b:
                                light_a = q
                else:
                    # -- v1 framing ------------------------------------------------------------
                    q = a
                    while q < b and (buf[q] & 0xE0) == 0xE0:
                        flags = buf[q]
                        q += 1
                        if flags & 0x10:
                            q, code, nm = _rf_input(buf, q, b, flags, misc, nm, key + k)
                            k += 16  # room for the button events the input turns into
                            if code:
                                break
                        else:
                            if flags & 0x06:
                                code = E_WM_STATUS
                                break
                            if flags & 1:
                                if q >= b:
                                    code = E_WM_CUT
                                    break
                                misc[nm, M_ORDER] = key + k
                                misc[nm, M_TYPE] = MISC_BATTERY
                                misc[nm, M_BUTTONS] = buf[q]
                                nm += 1
                                k += 1
                                q += 1
                                continue
                        if flags & 0x08:
                            if q + 13 > b:
                                code = E_WM_CUT
                                break
                            ni = _rf_imu(st, buf, q, time16, imu_tc, imu_raw, imu_seq, imu_ord, ni, key + k)
                            k += 1
                            q += 13
                        break
                    if code == 0 and q < b:
                        light_a = q
                if code:
                    ne = _err(err, ne, i, code)
                if light_a >= 0:
                    if st[S_MODE] == 1:
                        ns, nw, ok = _raw1_block(buf, light_a, b, st, key + k, s_tc, s_ch, s_ootx, s_gen, s_ord, ns,
                                                 w_tc, w_ch, w_hw, w_half, w_ord, nw)
                        k += 16
                        if not ok:
                            ne = _err(err, ne, i, E_RAW1_NO_CHANNEL)
                    else:
                        cnt = raw0_pulses(buf, light_a, b, time16 >> 8, st[S_LAST_IMU32], r0)
                        if cnt < 0:
                            ne = _err(err, ne, i, E_RAW0)
                        for e in range(max(cnt, 0)):
                            np_ = _emit_pulse(st, True, r0[e, 0], r0[e, 1], r0[e, 2], key + k, p_tc, p_hw,
                                              p_len, p_ord, np_)
                            k += 1
    return (imu_tc[:ni], imu_raw[:ni], imu_seq[:ni], imu_ord[:ni], p_tc[:np_], p_hw[:np_], p_len[:np_],
            p_ord[:np_], s_tc[:ns], s_ch[:ns], s_ootx[:ns], s_gen[:ns], s_ord[:ns], w_tc[:nw], w_ch[:nw],
            w_hw[:nw], w_half[:nw], w_ord[:nw], l_rows[:nl], misc[:nm], err[:ne])


@njit(cache=True, nogil=True, _nrt=False)
def _rf_input(buf, q, b, flags, misc, nm, key):
    """The v1 input layout after an input-flags byte; returns (next q, error code, nm)."""
    misc[nm, M_ORDER] = key
    misc[nm, M_TYPE] = MISC_INPUT
    fl = 0
    if flags & 7:
        if flags & 1:
            if q >= b:
                return q, E_WM_CUT, nm
            misc[nm, M_BUTTONS] = buf[q]
            fl |= F_BUTTONS
            q += 1
        if flags & 4:
            if q >= b:
                return q, E_WM_CUT, nm
            misc[nm, M_TRIGGER] = buf[q]
            fl |= F_TRIGGER
            q += 1
        if flags & 2:
            if q + 4 > b:
                return q, E_WM_CUT, nm
            misc[nm, M_PADX] = _i16(buf, q)
            misc[nm, M_PADY] = _i16(buf, q + 2)
            fl |= F_PAD
            q += 4
    else:
        if q >= b:
            return q, E_WM_CUT, nm
        kind = buf[q]
        q += 1
        if kind != 0xA1:
            return q, E_WM_GEN2, nm
        if q + 7 > b:
            return q, E_WM_CUT, nm
        misc[nm, M_TOUCH] = buf[q]
        misc[nm, M_F0] = buf[q + 1]
        misc[nm, M_F1] = buf[q + 2]
        misc[nm, M_F2] = buf[q + 3]
        misc[nm, M_F3] = buf[q + 4]
        misc[nm, M_GRIP] = buf[q + 5]
        misc[nm, M_PADF] = buf[q + 6]
        fl |= F_KNUCKLES
        q += 7
    misc[nm, M_FLAGS] = fl
    return q, 0, nm + 1
