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
correctly rounded double for up to 15 significant digits and decimal exponents within +-22, as
libsurvive prints them; other numbers come within a few ulp).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from survive_py.sources.ascii_words import POW10_INT, data_pointer, digit_run, digits_value, load8

T_OTHER, T_IMU_RAW, T_IMU_CAL, T_PULSE, T_SWEEP, T_SYNC, T_ANGLE1, T_ANGLE2, T_POSE, T_EXT_POSE, T_VEL, \
    T_EXT_VEL, T_LH1_L, T_LH1_R = range(14)
NF = 12
_POW10 = np.array([10.0 ** k for k in range(309)])
"""10**k as doubles, k = 0..308: exact up to 22, correctly rounded beyond (CPython's float power)."""


@njit(cache=True, inline="always")
def _scale10(mant, exp10):
    """mant * 10**exp10 as a double: correctly rounded when mant < 2**53 and |exp10| <= 22 (one
    exact power of ten, one rounding); otherwise one rounded power of ten and one operation (two
    for |exp10| > 308, the subnormal end), within 2 ulp (the 1e22 steps it once took drifted to 5)."""
    v = float(mant)
    if exp10 > 308:
        return v * 1e308 * _POW10[min(exp10 - 308, 308)]
    if exp10 < -308:
        return v / 1e308 / _POW10[min(-exp10 - 308, 308)]
    if exp10 < 0:
        return v / _POW10[-exp10]
    return v * _POW10[exp10]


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
    v = math.ldexp(float(mant), e - shift)  # exact: no intermediate power of two to underflow
    return (-v if neg else v), True


@njit(cache=True, inline="always")
def _number(buf, i, end):
    """Parse a decimal (or C99 hex) number filling buf[i:end]; returns (value, ok)."""
    neg = False
    if i < end and (buf[i] == 45 or buf[i] == 43):  # - +
        neg = buf[i] == 45
        i += 1
    if i + 1 < end and buf[i] == 48 and (buf[i + 1] == 120 or buf[i + 1] == 88):  # 0x
        return _hexfloat(buf, i + 2, end, neg)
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
    if i < end and buf[i] == 46:  # .
        i += 1
        while i < end and 48 <= buf[i] <= 57:
            if nd < 18:
                mant = mant * 10 + (buf[i] - 48)
                nd += 1 if (mant > 0) else 0
                exp10 -= 1
            seen = True
            i += 1
    if i < end and (buf[i] == 101 or buf[i] == 69):  # e E
        e, i, ed = _exponent(buf, i + 1, end)
        if not ed:
            return 0.0, False
        exp10 += e
    if not seen or i != end:
        return 0.0, False
    v = _scale10(mant, exp10)
    return (-v if neg else v), True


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


# Token terminators: space, newline and CR (a CR other than the one before the newline makes its
# line unreadable here, so Python sees it).  Written as plain byte comparisons: numba compiles a
# helper returning a bool of ``or`` terms into far slower code than an index-returning one.
@njit(cache=True, inline="always")
def _token_end(buf, i, n):
    while i < n:
        c = buf[i]
        if c == 32 or c == 10 or c == 13:
            break
        i += 1
    return i


@njit(cache=True, inline="always")
def _skip_spaces(buf, i, n):
    while i < n and buf[i] == 32:
        i += 1
    return i


@njit(cache=True)
def _number_token(buf, a, n):
    """The general parser over the whole token at buf[a:]: returns (value, token end, ok)."""
    b = _token_end(buf, a, n)
    v, ok = _number(buf, a, b)
    return v, b, ok


@njit(cache=True, inline="always")
def _digits(buf, i, n, mant, nd):
    """Append the digits at buf[i:n] to the mantissa, a word at a time; (mant, digits, next index).
    Returns nd > 18 (and stops) when the mantissa would no longer fit an int64 exactly."""
    while True:
        w = load8(buf, i, n)
        k = min(digit_run(w), n - i)
        if k <= 0:
            break
        if nd + k > 18:
            return mant, np.int64(19), i
        mant = mant * POW10_INT[k] + digits_value(w, k)
        nd += k
        i += k
        if k < 8:
            break
    return mant, nd, i


@njit(cache=True, inline="always")
def _field(buf, i, n):
    """The number whose token starts at buf[i]: returns (value, token end, ok).

    The common forms (``-12``, ``0.916881``, ``-6.186729e-02``) a word at a time; any other token
    (hex floats, ``nan``, more than 18 digits, garbage) is handed to ``_number`` over its whole
    extent.  Both give the same double for the same text."""
    a = i
    neg = False
    c = buf[i]
    if c == 45:
        neg = True
        i += 1
    elif c == 43:
        i += 1
    mant, nd, i = _digits(buf, i, n, np.int64(0), np.int64(0))
    exp10 = np.int64(0)
    if nd <= 18 and i < n and buf[i] == 46:
        nd_int = nd
        mant, nd, i = _digits(buf, i + 1, n, mant, nd)
        exp10 = nd_int - nd
    if nd == 0 or nd > 18:
        return _number_token(buf, a, n)
    if i < n and (buf[i] == 101 or buf[i] == 69):
        e, i, ed = _exponent(buf, i + 1, n)
        if not ed:
            return _number_token(buf, a, n)
        exp10 += e
    if i < n:
        c = buf[i]
        if c != 32 and c != 10 and c != 13:
            return _number_token(buf, a, n)
    v = _scale10(mant, exp10)
    return (-v if neg else v), i, True


class LineBuffers:
    """Reusable output rows of the parser: ``parse(arr, n)`` fills them and returns views of the
    rows written (valid until the next ``parse``).  Reusing them saves allocating and faulting in
    ~5 MB of fresh memory per megabyte of text; they grow when a block needs more rows."""

    __slots__ = ("start", "stop", "code", "dev", "tim", "nfl", "flts")

    def __init__(self, rows: int = 0) -> None:
        self._allocate(max(int(rows), 64))

    def _allocate(self, rows: int, keep: int = 0) -> None:
        old = [getattr(self, k, None) for k in self.__slots__]
        self.start = np.empty(rows, np.int64)
        self.stop = np.empty(rows, np.int64)
        self.code = np.empty(rows, np.int8)
        self.dev = np.empty(rows, np.int64)  # written for the fast line types only (as is tim)
        self.tim = np.empty(rows, np.float64)
        self.nfl = np.empty(rows, np.int8)
        self.flts = np.empty((rows, NF), np.float64)  # only the fields of each line type are written
        if keep:
            for k, a in zip(self.__slots__, old):
                getattr(self, k)[:keep] = a[:keep]

    def parse(self, arr: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
        """``parse_lines(arr, n)`` into these buffers."""
        n = min(int(n), len(arr))
        # room for lines of 24 bytes on average (recordings average 35-70): no pass to count them
        need = n // 24 + 64
        if len(self.start) < need:
            self._allocate(need)
        m, p = _parse_into(arr, n, 0, 0, self.start, self.stop, self.code, self.dev, self.tim, self.nfl, self.flts)
        while p < n:  # shorter lines than that
            self._allocate(2 * len(self.start), keep=m)
            m, p = _parse_into(arr, n, p, m, self.start, self.stop, self.code, self.dev, self.tim, self.nfl,
                               self.flts)
        return (self.start[:m], self.stop[:m], self.code[:m], self.dev[:m], self.tim[:m], self.nfl[:m],
                self.flts[:m])


def parse_lines(arr: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """See the module docstring.  Returns (start, end, code, dev_hash, time_s, n_fields, fields),
    in arrays of their own (``LineBuffers`` reuses them instead).

    One pass: each token is read where it starts (the run time and the fields as numbers, the
    device token into its hash), so a byte is looked at about once.  Every helper gets the data
    as a pointer (see ``ascii_words``); the kernel releases the GIL."""
    return LineBuffers(min(int(n), len(arr)) // 24 + 64).parse(arr, n)


@njit(cache=True, nogil=True, _nrt=False)
def _parse_into(arr, n, p, m, start, stop, code, dev, tim, nfl, flts):
    """Lines from byte ``p`` into rows ``m..`` until the data or the rows end; returns (rows, byte)."""
    buf = data_pointer(arr)
    cap = start.shape[0]
    while p < n and m < cap:
        start[m] = p
        c = T_OTHER
        nf = 0
        i = _skip_spaces(buf, p, n)
        if i < n and buf[i] != 10 and buf[i] != 13:
            t, i, ok = _field(buf, i, n)
            i = _skip_spaces(buf, i, n)
            if ok and i < n and buf[i] != 10 and buf[i] != 13:
                h = np.uint64(14695981039346656037)
                while i < n:
                    ch = buf[i]
                    if ch == 32 or ch == 10 or ch == 13:
                        break
                    h = (h ^ np.uint64(ch)) * np.uint64(1099511628211)
                    i += 1
                i = _skip_spaces(buf, i, n)
                if i < n and buf[i] != 10 and buf[i] != 13:
                    a = i
                    i = _token_end(buf, i, n)
                    c = _type_code(buf, a, i)
                    if c != T_OTHER:
                        tim[m] = t
                        dev[m] = np.int64(h & np.uint64(0x7FFFFFFFFFFFFFFF))
        if c != T_OTHER:
            good = True
            i = _skip_spaces(buf, i, n)
            if c == T_LH1_L or c == T_LH1_R:  # the axis letter
                ax = buf[i] if i < n else 0
                if (ax != 88 and ax != 89) or _token_end(buf, i, n) != i + 1:
                    good = False
                flts[m, 0] = 0.0 if ax == 88 else 1.0
                nf = 1
                i = _skip_spaces(buf, _token_end(buf, i, n), n)
            while good and i < n and buf[i] != 10 and buf[i] != 13:
                if nf >= NF:
                    good = False
                    break
                v, i, ok = _field(buf, i, n)
                if not ok:
                    good = False
                    break
                flts[m, nf] = v
                nf += 1
                i = _skip_spaces(buf, i, n)
            if good and i < n and buf[i] == 13 and i + 1 < n and buf[i + 1] != 10:
                good = False  # a CR inside the line
            if good and not (nf == _NFIELDS[c] or ((c == T_IMU_RAW or c == T_IMU_CAL) and nf == 12)):
                good = False
            if not good:
                c = T_OTHER
        nfl[m] = nf
        code[m] = c
        while i < n and buf[i] != 10:  # the rest of the line (all of it for the other types)
            i += 1
        e = i
        if e > p and buf[e - 1] == 13:
            e -= 1
        stop[m] = e
        m += 1
        p = i + 1
    return m, p


@njit(cache=True, nogil=True)
def group_rows(code, dev, a, b, category, ncat):
    """Rows ``a..b-1`` whose type's ``category[code]`` is not 0, grouped by device (in the order
    the devices first appear) and then by category, each group in line order.

    Returns ``(hashes, offsets, rows)``: group ``j * ncat + cat`` (device ``hashes[j]``) is
    ``rows[offsets[g]:offsets[g + 1]]``.  One counting pass and one placing pass: no sort."""
    n = max(b - a, 0)
    hashes = np.empty(16, np.int64)
    counts = np.zeros(16 * ncat, np.int64)
    group = np.empty(n, np.int64)
    nd = 0
    last_h = np.int64(0)
    last_j = -1
    for k in range(n):
        cat = category[code[a + k]]
        if cat == 0:
            group[k] = -1
            continue
        h = dev[a + k]
        if last_j >= 0 and h == last_h:
            j = last_j
        else:
            j = 0
            while j < nd and hashes[j] != h:
                j += 1
            if j == nd:
                if nd == hashes.shape[0]:  # more devices than room: twice the room
                    more_h = np.empty(2 * nd, np.int64)
                    more_h[:nd] = hashes
                    more_c = np.zeros(2 * nd * ncat, np.int64)
                    more_c[:nd * ncat] = counts
                    hashes, counts = more_h, more_c
                hashes[nd] = h
                nd += 1
            last_h = h
            last_j = j
        g = j * ncat + cat
        group[k] = g
        counts[g] += 1
    offsets = np.zeros(nd * ncat + 1, np.int64)
    for g in range(nd * ncat):
        offsets[g + 1] = offsets[g] + counts[g]
    rows = np.empty(offsets[nd * ncat], np.int64)
    fill = offsets[:nd * ncat].copy()
    for k in range(n):
        g = group[k]
        if g >= 0:
            rows[fill[g]] = a + k
            fill[g] += 1
    return hashes[:nd].copy(), offsets, rows


@njit(cache=True, nogil=True)
def devices_with(code, dev, c1, c2):
    """The distinct device hashes of the lines whose type code is ``c1`` or ``c2``."""
    found = np.empty(16, np.int64)
    nd = 0
    last = np.int64(0)
    for k in range(code.shape[0]):
        if code[k] != c1 and code[k] != c2:
            continue
        h = dev[k]
        if nd and h == last:
            continue
        j = 0
        while j < nd and found[j] != h:
            j += 1
        if j == nd:
            if nd == found.shape[0]:
                more = np.empty(2 * nd, np.int64)
                more[:nd] = found
                found = more
            found[nd] = h
            nd += 1
        last = h
    return found[:nd].copy()
