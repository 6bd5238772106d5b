"""Compiled (numba) OOTX framing: bits in, complete frames out (the loop of
``decoder.ootx.OotxFramer``, its only implementation).

``framer_run(st, buf, bits, counts, out)`` feeds ``bits[i]`` (1, 0, or -1 = unknown) ``counts[i]``
times each; ``st`` (int64, ``F_*`` layout) and ``buf`` (uint8, ``BUFFER_BYTES``) carry the state
between calls.  Each completed frame is copied into a row of ``out`` (its first ``6 + padded
length`` bytes: u16 length, payload, pad, CRC32) and its input index recorded; returns the number
of frames.  The CRC is checked by the caller (zlib).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Every kernel here is compiled without numba's reference counting (``_nrt=False``: none of them
# allocates) and releases the GIL: numba otherwise pays two atomic operations for every array
# passed to a helper, per light event.

BUFFER_BYTES = 512  # a frame longer than this is dropped (the length field was garbage)
F_SHIFT, F_SINCE, F_OPEN, F_BYTE, F_BIT, F_NEED, F_BITS, F_UNKNOWN, F_GUESSED, F_PREAMBLES, F_BAD_SYNC, \
    F_FRAMES, F_OVERFLOWS = range(13)
STATE_SIZE = 16


def new_state() -> np.ndarray:
    st = np.zeros(STATE_SIZE, np.int64)
    st[F_SHIFT] = 0xFFFFFFFF  # the last bits seen, newest in bit 0 (starts as ones: no preamble)
    st[F_NEED] = 6
    return st


@njit(cache=True, nogil=True, _nrt=False)
def _close(st, buf):
    st[F_OPEN] = 0
    st[F_BYTE] = 0
    st[F_BIT] = 0
    st[F_NEED] = 6
    buf[0] = 0
    buf[1] = 0


@njit(cache=True, nogil=True, _nrt=False)
def framer_run(st, buf, bits, counts, out, out_at):
    nf = 0
    for i in range(len(bits)):
        for _ in range(counts[i]):
            bit = bits[i]
            st[F_BITS] += 1
            if bit < 0:
                st[F_UNKNOWN] += 1
                if st[F_OPEN]:
                    eff = 1
                else:
                    eff = 1 if (st[F_SHIFT] & 0x1FFFF) == 0 else 0
            else:
                eff = 1 if bit else 0
                bit = eff
            st[F_SHIFT] = ((st[F_SHIFT] << 1) | eff) & 0xFFFFFFFF
            st[F_SINCE] += 1
            if (st[F_SHIFT] & 0x3FFFF) == 1:  # 17 zeros then a one
                st[F_PREAMBLES] += 1
                _close(st, buf)
                st[F_OPEN] = 1
                st[F_SINCE] = 0
                continue
            if st[F_SINCE] > 16:  # a sync bit
                st[F_SINCE] = 0
                if bit == 0:
                    if st[F_OPEN]:
                        st[F_BAD_SYNC] += 1
                    _close(st, buf)
                continue
            if not st[F_OPEN]:
                continue
            j = st[F_BYTE]
            mask = 0x80 >> st[F_BIT]
            if bit > 0:
                buf[j] |= mask
            elif bit == 0:
                buf[j] &= ~mask & 0xFF
            else:
                st[F_GUESSED] += 1
            st[F_BIT] += 1
            if st[F_BIT] < 8:
                continue
            st[F_BIT] = 0
            j += 1
            st[F_BYTE] = j
            if j == 2:
                length = np.int64(buf[0]) | (np.int64(buf[1]) << 8)
                st[F_NEED] = 6 + length + (length & 1)
                if st[F_NEED] > BUFFER_BYTES:
                    st[F_OVERFLOWS] += 1
                    _close(st, buf)
                    continue
            if j < st[F_NEED] or j < 6:
                continue
            st[F_FRAMES] += 1
            if nf < out.shape[0]:
                for k in range(j):
                    out[nf, k] = buf[k]
                out_at[nf] = i
                nf += 1
            _close(st, buf)
    return nf
