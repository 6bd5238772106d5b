"""Watchman "raw0" LH1 light data, as RF devices send it: sensor bytes at the front, variable-length
time deltas read from the back, and the 24-bit time of the last edge in the final three bytes.

Layout of a light block ``b[0:n]``::

    S S ... S | D D ... D | T T T        (S: sensor << 3 | edge count; D: VLQ deltas; T: 24-bit LE)

The deltas are read backwards from just before ``T``; each is a VLQ whose stop bit (0x80) sits on
its lowest-address, least-significant byte. ``times[0]`` is the end time; each delta steps back.
For N sensors there are 2N - 1 deltas.  Pulses are paired per sensor byte in order: its end is the
next unused time index, its start ``edge_count + 1`` indices further back.
"""

from __future__ import annotations

import numpy as np

from decoder.kernels_usb import raw0_pulses


class Raw0Error(ValueError):
    """A light block that cannot be parsed (the numbers follow libsurvive's fault codes)."""


def parse_raw0(block: bytes, time_msb: int, reference32: int) -> list[tuple[int, int, int]]:
    """Pulses of one light block as ``(hw_sensor, start_time32, length_ticks)``, in ascending start
    time.  ``time_msb`` is the packet's time MSB byte (bits 24..31 of the device clock) and
    ``reference32`` the last IMU time, against which the 24-bit end time is placed.  (The decoder
    runs the same kernel, ``decoder.kernels_usb.raw0_pulses``, inside its report loop.)"""
    buf = np.frombuffer(bytes(block), np.uint8)
    out = np.empty((8, 3), np.int64)
    n = raw0_pulses(buf, 0, len(buf), time_msb, reference32, out)
    if n < 0:
        raise Raw0Error(f"raw0 light block does not parse (libsurvive fault {-n})")
    return [tuple(r) for r in out[:n].tolist()]
