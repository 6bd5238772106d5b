"""Raw byte access and word-at-a-time reading of ASCII digits for compiled parsers (numba).

``data_pointer(arr)`` gives a uint8 array's data as a plain pointer.  Helpers that take the
pointer instead of the array cost nothing per call, where numba pays two atomic reference-count
operations for every call (inlined or not) that passes an array: in a parser that calls a helper
per token that was most of its time.  The caller keeps the array alive and checks bounds.

``load8(p, i, size)`` reads bytes ``i..i+7`` as one little-endian ``uint64`` (zero bytes past
``size``), ``digit_run(w)`` counts the ASCII digits at the start of such a word and
``digits_value(w, k)`` converts its first ``k`` digits, all without a branch per byte: parsing
one digit at a time mispredicts the end of every number, which cost the parser more than the
arithmetic.  Every bit operation stays in ``uint64`` (numba turns mixed signed/unsigned integer
arithmetic into float64).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.cpython.unsafe.numbers import trailing_zeros
from numba.extending import intrinsic

_U = np.uint64
_HIGH = _U(0x8080808080808080)
_LOW7 = _U(0x7F7F7F7F7F7F7F7F)
_NIBBLE = _U(0x0F0F0F0F0F0F0F0F)
POW10_INT = np.array([10 ** k for k in range(19)], np.int64)


@intrinsic
def data_pointer(typingctx, arr):
    """The data of a C-contiguous uint8 array as a ``uint8*``."""
    if not (isinstance(arr, types.Array) and arr.dtype == types.uint8 and arr.layout == "C"):
        return None

    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return types.CPointer(types.uint8)(arr), codegen


@intrinsic
def _unaligned_u64(typingctx, ptr, idx):
    """Bytes ``ptr[idx:idx+8]`` as one little-endian uint64 (one unaligned load)."""
    if not (isinstance(ptr, types.CPointer) and ptr.dtype == types.uint8 and isinstance(idx, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        addr = builder.bitcast(builder.gep(args[0], [args[1]]), ir.IntType(64).as_pointer())
        return builder.load(addr, align=1)

    return types.uint64(ptr, idx), codegen


@njit(cache=True, inline="always")
def load8(p, i, size):
    """Bytes ``p[i:i+8]`` as a little-endian uint64 (byte ``i`` lowest); bytes at ``size`` and past are 0."""
    if i + 8 <= size:
        return _unaligned_u64(p, i)
    w = _U(0)
    for k in range(max(0, min(8, size - i))):
        w |= _U(p[i + k]) << _U(8 * k)
    return w


@njit(cache=True, inline="always")
def digit_run(w):
    """How many of the word's bytes, from the lowest, are ASCII digits before the first other byte (0-8)."""
    a = w & _LOW7
    at_least_0 = a + _U(0x5050505050505050)  # high bit set where the byte is >= '0'
    above_9 = a + _U(0x4646464646464646)  # high bit set where the byte is > '9'
    other = (~at_least_0 | above_9 | w) & _HIGH  # (w: bytes >= 0x80 are no digits)
    if other == _U(0):
        return np.int64(8)
    return np.int64(trailing_zeros(other) >> _U(3))


@njit(cache=True, inline="always")
def digits_value(w, k):
    """The decimal value of the word's first ``k`` (1-8) bytes, which are digits."""
    v = w & _NIBBLE
    if k < 8:
        v = v << _U(8 * (8 - k))  # leading zero digits
    v = ((v * _U(1 + (10 << 8))) >> _U(8)) & _U(0x00FF00FF00FF00FF)
    v = ((v * _U(1 + (100 << 16))) >> _U(16)) & _U(0x0000FFFF0000FFFF)
    v = (v * _U(1 + (10000 << 32))) >> _U(32)
    return np.int64(v & _U(0xFFFFFFFF))
