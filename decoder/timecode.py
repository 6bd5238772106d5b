"""Device clocks: 48 MHz tick counts, extended from the wire's 16/24/32-bit fields to one
monotonic 64-bit count per device stream.

* ``extend24(t24, reference)``: a 24-bit light time placed next to a 32-bit reference (the last IMU
  time): take the reference's top 8 bits, then step by 2**24 when that lands more than 2**23 away.
* ``TimecodeExtender``: 32-bit times to 64 bits: keep the previous value's upper 32 bits and step by
  2**32 when the jump exceeds 2**31 (so the count survives the 89.48 s wrap).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from solver.units import TICKS_PER_SECOND  # noqa: F401  (re-exported: the clock's one definition)

_2_23 = 1 << 23
_2_24 = 1 << 24
_2_31 = 1 << 31
_2_32 = 1 << 32
_M32 = 0xFFFFFFFF


def extend24(t24: int, reference32: int) -> int:
    """A 24-bit time next to a 32-bit reference, as a 32-bit time (wrapped to [0, 2**32)).
    (The report kernels place every LH2 time this way, with :func:`place24`.)"""
    return int(place24(np.int64(t24 & 0xFFFFFF), np.int64(reference32)))


@njit(cache=True, nogil=True, _nrt=False)
def place24(t24, ref):
    """A 24-bit time placed next to a 32-bit reference (``ref`` < 0: no reference, ``t24`` as it is)."""
    if ref < 0:
        return t24
    t = (ref & 0xFF000000) | t24
    d = t - ref
    if d > _2_23:
        t -= _2_24
    elif d < -_2_23:
        t += _2_24
    return t & _M32


class TimecodeExtender:
    """Extends one stream of 32-bit tick counts to 64 bits (first value kept as it is)."""

    __slots__ = ("_last",)

    def __init__(self) -> None:
        self._last = -1

    @property
    def last(self) -> int:
        """The last 64-bit value (-1 before the first)."""
        return self._last

    def __call__(self, t32: int) -> int:
        self._last = int(_extend_one(np.int64(self._last), np.int64(t32)))
        return self._last

    def extend_many(self, times32: np.ndarray) -> np.ndarray:
        """``[self(t) for t in times32]`` in one compiled pass (int64 array in, int64 array out)."""
        t = np.asarray(times32, np.int64)
        if not len(t):
            return t & 0xFFFFFFFF
        out = _extend32(t, np.int64(self._last))
        self._last = int(out[-1])
        return out


@njit(cache=True, nogil=True, _nrt=False)
def _extend_one(last, t32):
    """The 64-bit value of the 32-bit time ``t32`` that follows ``last`` (-1: the first value)."""
    t32 &= 0xFFFFFFFF
    if last < 0:
        return t32
    t = (last & ~0xFFFFFFFF) | t32
    d = t - last
    if d > _2_31:
        t -= _2_32
    elif d < -_2_31:
        t += _2_32
    if t < 0:  # before the very first value of the stream: keep within the first epoch
        t += _2_32
    return t


@njit(cache=True, nogil=True)
def _extend32(t32, last):
    """``TimecodeExtender.__call__`` over an array, starting from ``last`` (-1: nothing yet)."""
    out = np.empty(t32.shape[0], np.int64)
    for k in range(t32.shape[0]):
        last = _extend_one(last, t32[k])
        out[k] = last
    return out
