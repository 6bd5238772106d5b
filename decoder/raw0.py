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

from decoder.timecode import extend24

MAX_TIMES = 16


class Raw0Error(ValueError):
    """A light block that cannot be parsed (the numbers follow libsurvive's fault codes)."""


def parse_raw0(block: bytes | memoryview, time_msb: int, reference32: int) -> list[tuple[int, int, int]]:
    """Pulses of one light block as ``(hw_sensor, start_time32, length_ticks)``, in ascending start
    time.  ``time_msb`` is the packet's time MSB byte (bits 24..31 of the device clock) and
    ``reference32`` the last IMU time, against which the 24-bit end time is placed."""
    n = len(block)
    if n <= 3:
        return []
    end24 = block[n - 3] | (block[n - 2] << 8) | (block[n - 1] << 16)
    t = ((time_msb & 0xFF) << 24) | end24
    d = t - reference32
    if d > (1 << 23):
        t -= 1 << 24
    elif d < -(1 << 23):
        t += 1 << 24
    times = [t]
    ids = 0  # index of the next sensor byte
    p = n - 4  # next delta byte, read backwards
    # Read deltas while the sensor bytes needed for them (one per two times) stay before them.
    while ids + (len(times) - 1 >> 1) < p:
        start_p = p
        delta = 0
        ok = False
        while True:
            b = block[p]
            delta = (delta << 7) | (b & 0x7F)
            p -= 1
            if b & 0x80:
                ok = True
                break
            if ids + (len(times) - 1 >> 1) > p:
                p = start_p
                break
        if not ok:
            break
        if len(times) >= MAX_TIMES:
            raise Raw0Error("more than 16 edge times (fault 8)")
        t -= delta
        times.append(t)
    k = len(times) - 1  # index of the last time
    if k % 2 == 0 and k > 0:
        # an odd number of edges: the last delta belongs to the sensor bytes; give it back
        times.pop()
        k -= 1
        p += 1
        while not block[p] & 0x80:
            p += 1
    if k == 0:
        return []
    sensor_bytes = p - ids + 1
    n_events = (k + 1) >> 1
    if sensor_bytes > n_events:
        ids = p - (k >> 1)  # leading bytes are not sensor bytes (seen with LH2 data in raw0 mode)
    used = [False] * len(times)
    out = []
    ti = -1
    for i in range(n_events):
        sb = block[ids + i]
        ti += 1
        while ti < len(times) and used[ti]:
            ti += 1
        if ti >= len(times):
            raise Raw0Error("ran out of edge times (fault 2/3)")
        si = ti + (sb & 7) + 1
        if si >= len(times) or used[si]:
            raise Raw0Error("edge count points past the edge times (fault 4/5)")
        used[si] = True
        length = times[ti] - times[si]
        if length < 0 or length > 0xFFFF:
            raise Raw0Error(f"pulse length {length} ticks out of range (fault 6)")
        out.append((si, (sb >> 3) & 0x1F, times[si] & 0xFFFFFFFF, length))
    out.sort(key=lambda e: -e[0])  # higher index = earlier start
    return [(s, st, ln) for _, s, st, ln in out]


__all__ = ["parse_raw0", "Raw0Error", "extend24"]
