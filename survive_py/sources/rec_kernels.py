"""Compiled (numba) parsing of the frequent line types of libsurvive recordings.

``parse_lines(buf, n)`` splits ``buf[:n]`` (whole lines) and parses the numeric line types in
place: ``i``/``I`` (IMU), ``C`` (LH1 pulse), ``W``/``Y`` (LH2 sweep/sync), ``A``/``B`` (angles),
``L``/``R`` (libsurvive's disambiguated LH1 sweeps), ``POSE``/``EXTERNAL_POSE`` and
``VELOCITY``/``EXTERNAL_VELOCITY``.  Every other line (and any line these rules cannot read) is
left to the Python parser in ``survive_py.sources.rec``, which sees them in order.

Per line the kernel returns: the line's start and end, a type code (``T_*``; 0 = for Python),
the FNV-1a hash of the device token (the Python side maps hashes to names), the run time, and the
fields after the type as float64 (``NF`` columns; exact for every integer field, which are below
2**53; the axis letter of ``L``/``R`` lines becomes 0 for X, 1 for Y).  Decimal numbers are parsed exactly (the mantissa as an
integer, then one division or multiplication by an exact power of ten, so the result is the
correctly rounded double for up to 15 significant digits, as libsurvive prints them).
"""

from __future__ import annotations

import numpy as np
from numba import njit

T_OTHER, T_IMU_RAW, T_IMU_CAL, T_PULSE, T_SWEEP, T_SYNC, T_ANGLE1, T_ANGLE2, T_POSE, T_EXT_POSE, T_VEL, \
    T_EXT_VEL, T_LH1_L, T_LH1_R = range(14)
NF = 12
_POW10 = np.array([10.0 ** k for k in range(23)])


@njit(cache=True, inline="always")
def _hexdigit(c):
    if 48 <= c <= 57:
        return c - 48
    if 97 <= c <= 102:
        return c - 87
    if 65 <= c <= 70:
        return c - 55
    return -1


@njit(cache=True, inline="always")
def _exponent(buf, i, end):
    """A signed decimal exponent at buf[i:]; returns (value, next index, any digits)."""
    neg = False
    if i < end and (buf[i] == 45 or buf[i] == 43):
        neg = buf[i] == 45
        i += 1
    e = 0
    ed = False
    while i < end and 48 <= buf[i] <= 57:
        e = e * 10 + (buf[i] - 48)
        ed = True
        i += 1
    return (-e if neg else e), i, ed


@njit(cache=True)
def _hexfloat(buf, i, end, neg):
    """C99 ``%a`` hex float after its sign and ``0x``: returns (value, ok)."""
    mant = np.int64(0)
    shift = 0
    seen = False
    while i < end and _hexdigit(buf[i]) >= 0:
        mant = mant * 16 + _hexdigit(buf[i])
        seen = True
        i += 1
    if i < end and buf[i] == 46:
        i += 1
        while i < end and _hexdigit(buf[i]) >= 0:
            mant = mant * 16 + _hexdigit(buf[i])
            shift += 4
            seen = True
            i += 1
    if not seen or i >= end or (buf[i] != 112 and buf[i] != 80):  # p P
        return 0.0, False
    e, i, ed = _exponent(buf, i + 1, end)
    if not ed or i != end:
        return 0.0, False
    v = float(mant) * 2.0 ** (e - shift)
    return (-v if neg else v), True


@njit(cache=True, inline="always")
def _number(buf, i, end):
    """Parse a decimal (or C99 hex) number at buf[i:end]; returns (value, is_int, ok, int value)."""
    neg = False
    if i < end and (buf[i] == 45 or buf[i] == 43):  # - +
        neg = buf[i] == 45
        i += 1
    if i + 1 < end and buf[i] == 48 and (buf[i + 1] == 120 or buf[i + 1] == 88):  # 0x
        v, ok = _hexfloat(buf, i + 2, end, neg)
        return v, False, ok, np.int64(0)
    mant = np.int64(0)
    nd = 0
    exp10 = 0
    seen = False
    while i < end and 48 <= buf[i] <= 57:
        if nd < 18:
            mant = mant * 10 + (buf[i] - 48)
            nd += 1 if (mant > 0) else 0
        else:
            exp10 += 1
        seen = True
        i += 1
    is_int = True
    if i < end and buf[i] == 46:  # .
        is_int = False
        i += 1
        while i < end and 48 <= buf[i] <= 57:
            if nd < 18:
                mant = mant * 10 + (buf[i] - 48)
                nd += 1 if (mant > 0) else 0
                exp10 -= 1
            seen = True
            i += 1
    if i < end and (buf[i] == 101 or buf[i] == 69):  # e E
        is_int = False
        e, i, ed = _exponent(buf, i + 1, end)
        if not ed:
            return 0.0, False, False, np.int64(0)
        exp10 += e
    if not seen or i != end:
        return 0.0, False, False, np.int64(0)
    if mant >= (np.int64(1) << 53) or exp10 > 22 or exp10 < -22:
        v = float(mant) * 10.0 ** exp10
    elif exp10 < 0:
        v = float(mant) / _POW10[-exp10]
    else:
        v = float(mant) * _POW10[exp10]
    iv = -mant if neg else mant
    return (-v if neg else v), is_int and exp10 == 0, True, iv


_ONE_CHAR = np.zeros(256, np.int8)  # one-letter line types -> T_*
for _ch, _code in (("i", T_IMU_RAW), ("I", T_IMU_CAL), ("C", T_PULSE), ("W", T_SWEEP), ("Y", T_SYNC), ("A", T_ANGLE1),
                   ("B", T_ANGLE2), ("L", T_LH1_L), ("R", T_LH1_R)):
    _ONE_CHAR[ord(_ch)] = _code
# fields after the type, per T_* (IMU lines: 9 without, 12 with magnetometer fields)
_NFIELDS = np.array([0, 9, 9, 3, 4, 4, 6, 5, 7, 7, 6, 6, 7, 7], np.int8)


@njit(cache=True, inline="always")
def _type_code(buf, a, b):
    n = b - a
    c = buf[a]
    if n == 1:
        return _ONE_CHAR[c]
    if n == 4 and c == 80 and buf[a + 1] == 79 and buf[a + 2] == 83 and buf[a + 3] == 69:  # POSE
        return T_POSE
    if n == 8 and c == 86 and buf[a + 1] == 69 and buf[a + 7] == 89:  # VELOCITY
        return T_VEL
    if n == 13 and c == 69 and buf[a + 9] == 80 and buf[a + 12] == 69:  # EXTERNAL_POSE
        return T_EXT_POSE
    if n == 17 and c == 69 and buf[a + 9] == 86 and buf[a + 16] == 89:  # EXTERNAL_VELOCITY
        return T_EXT_VEL
    return T_OTHER


@njit(cache=True)
def parse_lines(buf, n):
    """See the module docstring.  Returns (start, end, code, dev_hash, time_s, n_fields, fields)."""
    cap = 1
    for k in range(n):  # counting is cheaper than over-allocating 12 columns per possible line
        if buf[k] == 10:
            cap += 1
    start = np.empty(cap, np.int64)
    stop = np.empty(cap, np.int64)
    code = np.zeros(cap, np.int8)
    dev = np.zeros(cap, np.int64)
    tim = np.zeros(cap, np.float64)
    nfl = np.zeros(cap, np.int8)
    flts = np.empty((cap, NF), np.float64)  # only the fields of each line type are written
    tok_a = np.empty(24, np.int64)
    tok_b = np.empty(24, np.int64)
    m = 0
    p = 0
    while p < n:
        q = p
        while q < n and buf[q] != 10:
            q += 1
        e = q
        if e > p and buf[e - 1] == 13:
            e -= 1
        start[m] = p
        stop[m] = e
        # tokens
        nt = 0
        i = p
        while i < e and nt < 24:
            while i < e and buf[i] == 32:
                i += 1
            if i >= e:
                break
            j = i
            while j < e and buf[j] != 32:
                j += 1
            tok_a[nt] = i
            tok_b[nt] = j
            nt += 1
            i = j
        c = T_OTHER
        if nt >= 3:
            t, _, ok, _ = _number(buf, tok_a[0], tok_b[0])
            if ok:
                tim[m] = t
                c = _type_code(buf, tok_a[2], tok_b[2])
                h = np.uint64(14695981039346656037)
                for k in range(tok_a[1], tok_b[1]):
                    h = (h ^ np.uint64(buf[k])) * np.uint64(1099511628211)
                dev[m] = np.int64(h & np.uint64(0x7FFFFFFFFFFFFFFF))
        if c != T_OTHER:
            nf = nt - 3
            nfl[m] = nf
            good = nf == _NFIELDS[c] or ((c == T_IMU_RAW or c == T_IMU_CAL) and nf == 12)
            if good:
                first = 3
                if c == T_LH1_L or c == T_LH1_R:
                    ax = buf[tok_a[3]]
                    if tok_b[3] - tok_a[3] != 1 or (ax != 88 and ax != 89):
                        good = False
                    flts[m, 0] = 0.0 if ax == 88 else 1.0
                    first = 4
                for k in range(first, nt):
                    v, _, ok, _ = _number(buf, tok_a[k], tok_b[k])
                    if not ok:
                        good = False
                        break
                    flts[m, k - 3] = v
            code[m] = c if good else T_OTHER
        m += 1
        p = q + 1
    return start[:m], stop[:m], code[:m], dev[:m], tim[:m], nfl[:m], flts[:m]
