"""The LH2 "raw1" light stream (wired report 0x28, and the light block of Watchman v2 packets).

A byte with bit 0 set is a channel marker: ``channel = b >> 4``; bit 2 means two base stations share
the channel; bits 0x0A must be clear (anything else ends the block).  Otherwise a little-endian
u32 word follows:

* bit 1 clear, SYNC: ``time24 = (w >> 2) & 0xFFFFFF``, OOTX bit = bit 26, generation bit = bit 27;
* bit 1 set, SWEEP: ``sensor = w >> 27`` (hardware id), ``time24 = (w >> 3) & 0xFFFFFF``,
  bit 2 = half clock (+0.5 tick).
"""

from __future__ import annotations

SYNC = 0
SWEEP = 1


class Raw1Error(ValueError):
    pass


def parse_raw1(block: bytes | memoryview) -> tuple[list[tuple[int, int, int, int, int]], int]:
    """Items ``(SYNC, channel, time24, ootx, gen)`` / ``(SWEEP, channel, time24, hw_sensor, half_clock)``
    and the number of bytes consumed.  Raises ``Raw1Error`` for a word with no channel before it
    (items parsed before are in the exception's ``args[1]``)."""
    out: list[tuple[int, int, int, int, int]] = []
    n = len(block)
    i = 0
    channel = -1
    while i < n:
        b = block[i]
        if b & 1:
            if b & 0x0A:
                break
            channel = b >> 4
            i += 1
            continue
        if i + 4 > n:
            break
        w = block[i] | block[i + 1] << 8 | block[i + 2] << 16 | block[i + 3] << 24
        if channel < 0:
            raise Raw1Error("raw1 word without a channel marker", out)
        if w & 2:
            out.append((SWEEP, channel, (w >> 3) & 0xFFFFFF, w >> 27, (w >> 2) & 1))
        else:
            out.append((SYNC, channel, (w >> 2) & 0xFFFFFF, (w >> 26) & 1, (w >> 27) & 1))
        i += 4
    return out, i
