"""The LH2 "raw1" light stream (wired report 0x28, and the light block of Watchman v2 packets).

A byte with bit 0 set is a channel marker: ``channel = b >> 4``; bit 2 means two base stations share
the channel; bits 0x0A must be clear (anything else ends the block).  Otherwise a little-endian
u32 word follows:

* bit 1 clear, SYNC: ``time24 = (w >> 2) & 0xFFFFFF``, OOTX bit = bit 26, generation bit = bit 27;
* bit 1 set, SWEEP: ``sensor = w >> 27`` (hardware id), ``time24 = (w >> 3) & 0xFFFFFF``,
  bit 2 = half clock (+0.5 tick).
"""

from __future__ import annotations

import numpy as np

from decoder import kernels_usb as K

SYNC = 0
SWEEP = 1


class Raw1Error(ValueError):
    pass


def parse_raw1(block: bytes) -> list[tuple[int, int, int, int, int]]:
    """Items ``(SYNC, channel, time24, ootx, gen)`` / ``(SWEEP, channel, time24, hw_sensor,
    half_clock)`` of one raw1 block, in stream order; raises ``Raw1Error`` for a word with no channel
    marker before it.  (The decoder runs the same kernel inside its report loop, where the 24-bit
    times are also placed against the last IMU time.)"""
    buf = np.frombuffer(bytes(block), np.uint8)
    st = K.new_state()
    m = len(buf) // 4 + 1
    i64, i16 = np.empty(m, np.int64), np.empty(m, np.int16)
    s_tc, s_ch, s_ootx, s_gen, s_ord = i64.copy(), i16.copy(), i16.copy(), i16.copy(), i64.copy()
    w_tc, w_ch, w_hw, w_half, w_ord = i64.copy(), i16.copy(), i16.copy(), i16.copy(), i64.copy()
    ns, nw, ok = K._raw1_block(buf, 0, len(buf), st, 0, s_tc, s_ch, s_ootx, s_gen, s_ord, 0,
                               w_tc, w_ch, w_hw, w_half, w_ord, 0)
    if not ok:
        raise Raw1Error("raw1 word without a channel marker")
    items = [(int(s_ord[i]), (SYNC, int(s_ch[i]), int(s_tc[i]), int(s_ootx[i]), int(s_gen[i]))) for i in range(ns)]
    items += [(int(w_ord[i]), (SWEEP, int(w_ch[i]), int(w_tc[i]), int(w_hw[i]), int(w_half[i]))) for i in range(nw)]
    return [it for _, it in sorted(items)]
