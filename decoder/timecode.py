"""Device clocks: 48 MHz tick counts, extended from the wire's 16/24/32-bit fields to one
monotonic 64-bit count per device stream.

* ``extend24(t24, reference)``: a 24-bit light time placed next to a 32-bit reference (the last IMU
  time): take the reference's top 8 bits, then step by 2**24 when that lands more than 2**23 away.
* ``TimecodeExtender``: 32-bit times to 64 bits: keep the previous value's upper 32 bits and step by
  2**32 when the jump exceeds 2**31 (so the count survives the 89.48 s wrap).
"""

from __future__ import annotations

import numpy as np

TICKS_PER_SECOND = 48_000_000
_2_23 = 1 << 23
_2_24 = 1 << 24
_2_31 = 1 << 31
_2_32 = 1 << 32


def extend24(t24: int, reference32: int) -> int:
    """A 24-bit time next to a 32-bit reference, as a 32-bit time (wrapped to [0, 2**32))."""
    t = (reference32 & 0xFF000000) | (t24 & 0xFFFFFF)
    d = t - reference32
    if d > _2_23:
        t -= _2_24
    elif d < -_2_23:
        t += _2_24
    return t & 0xFFFFFFFF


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
        last = self._last
        if last < 0:
            self._last = t32
            return t32
        t = (last & ~0xFFFFFFFF) | t32
        d = t - last
        if d > _2_31:
            t -= _2_32
        elif d < -_2_31:
            t += _2_32
        if t < 0:  # before the very first value of the stream: keep within the first epoch
            t += _2_32
        self._last = t
        return t

    def extend_many(self, times32: np.ndarray) -> np.ndarray:
        """Vectorised ``[self(t) for t in times32]`` (int64 array in, int64 array out)."""
        t = np.asarray(times32, np.int64) & 0xFFFFFFFF
        if not len(t):
            return t
        last = self._last
        prev = np.empty_like(t)
        prev[1:] = t[:-1]
        prev[0] = last & 0xFFFFFFFF if last >= 0 else t[0]
        d = t - prev
        d = np.where(d > _2_31, d - _2_32, np.where(d < -_2_31, d + _2_32, d))
        base = last if last >= 0 else t[0]
        out = base + np.cumsum(d)
        if last < 0 and out.min() < 0:  # before the very first value: keep within the first epoch
            out = np.where(out < 0, out + _2_32, out)
        self._last = int(out[-1])
        return out

    def extend24_many(self, times24: list[int], reference32: int) -> list[int]:
        """``[self(extend24(t, reference32)) for t in times24]`` in one pass (the hot path of LH2
        light); a negative ``reference32`` means no reference: each time is taken as it is."""
        out = []
        last = self._last
        top = reference32 & 0xFF000000
        for t24 in times24:
            if reference32 >= 0:
                t = top | t24
                d = t - reference32
                if d > _2_23:
                    t -= _2_24
                elif d < -_2_23:
                    t += _2_24
                t &= 0xFFFFFFFF
            else:
                t = t24
            if last >= 0:
                t |= last & ~0xFFFFFFFF
                d = t - last
                if d > _2_31:
                    t -= _2_32
                elif d < -_2_31:
                    t += _2_32
                if t < 0:
                    t += _2_32
            last = t
            out.append(t)
        self._last = last
        return out
