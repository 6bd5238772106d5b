"""The Watchman "raw0" LH1 light block, encoding side: the exact inverse of ``decoder.raw0``.

For N pulses (hardware sensor id, start tick, length ticks) the block is::

    S_1 .. S_N | VLQ(d_{2N-1}) .. VLQ(d_2) VLQ(d_1) | T0 T1 T2

* the 2N edge times sorted from the latest (``t_0``, always an end) to the earliest; ``T`` is the
  low 24 bits of ``t_0``, little-endian; ``d_i = t_{i-1} - t_i`` >= 0 ticks;
* ``VLQ(d)``: 7-bit groups, least significant first in address order, the stop bit 0x80 on the
  first (lowest-address) byte -- the decoder reads them backwards, most significant group first;
* sensor bytes ``hw << 3 | edge_count`` in the order of the pulses' ends in the sorted list;
  ``edge_count`` = the number of edges between a pulse's end and its start in that list (0..7).

At most 8 pulses (16 edges) fit a block; a pulse whose edge count would exceed 7 cannot be
encoded together with the pulses overlapping it (:func:`encodable`).
"""

from __future__ import annotations

MAX_PULSES = 8
MAX_EDGE_COUNT = 7


class Raw0EncodeError(ValueError):
    pass


def vlq(d: int) -> bytes:
    """``d`` >= 0 as the block's VLQ (forward order: stop bit on the first, least significant byte)."""
    if d < 0:
        raise Raw0EncodeError(f"negative delta {d}")
    groups = [d & 0x7F]
    d >>= 7
    while d:
        groups.append(d & 0x7F)
        d >>= 7
    return bytes([groups[0] | 0x80]) + bytes(groups[1:])


def _edges(pulses: list[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
    """Edges (time, is_start, pulse index) from the latest to the earliest; at equal times ends
    come before starts, then by pulse index (so a pulse's end always precedes its start)."""
    e = []
    for i, (_, start, length) in enumerate(pulses):
        if length <= 0:
            raise Raw0EncodeError(f"pulse length {length} must be positive")
        if length > 0xFFFF:
            raise Raw0EncodeError(f"pulse length {length} exceeds 16 bits")
        e.append((start + length, 0, i))
        e.append((start, 1, i))
    e.sort(key=lambda x: (-x[0], x[1], x[2]))
    return e


def encodable(pulses: list[tuple[int, int, int]]) -> bool:
    """True if these pulses fit one block (count, 16-bit lengths, edge counts <= 7, sensors < 32)."""
    if not pulses or len(pulses) > MAX_PULSES:
        return False
    try:
        edges = _edges(pulses)
    except Raw0EncodeError:
        return False
    pos = {}
    for k, (_, is_start, i) in enumerate(edges):
        pos[(i, is_start)] = k
    return all(0 <= s < 32 and pos[(i, 1)] - pos[(i, 0)] - 1 <= MAX_EDGE_COUNT
               for i, (s, _, _) in enumerate(pulses))


def encode_raw0(pulses: list[tuple[int, int, int]]) -> bytes:
    """The light block for ``pulses`` = [(hw_sensor, start_tick, length_ticks)] (ticks: the device
    clock; only the low 24 bits of the latest edge travel, the decoder restores the rest)."""
    if not encodable(pulses):
        raise Raw0EncodeError("pulses do not fit one raw0 block")
    edges = _edges(pulses)
    pos = {(i, s): k for k, (_, s, i) in enumerate(edges)}
    order = sorted(range(len(pulses)), key=lambda i: pos[(i, 0)])
    sensor_bytes = bytes((pulses[i][0] << 3) | (pos[(i, 1)] - pos[(i, 0)] - 1) for i in order)
    times = [t for t, _, _ in edges]
    deltas = b"".join(vlq(times[k - 1] - times[k]) for k in range(len(times) - 1, 0, -1))
    t0 = times[0] & 0xFFFFFF
    return sensor_bytes + deltas + bytes([t0 & 0xFF, (t0 >> 8) & 0xFF, t0 >> 16])


def block_size(pulses: list[tuple[int, int, int]]) -> int:
    """Bytes :func:`encode_raw0` needs for ``pulses`` (which must be encodable)."""
    edges = _edges(pulses)
    times = [t for t, _, _ in edges]
    return len(pulses) + sum(len(vlq(times[k - 1] - times[k])) for k in range(1, len(times))) + 3
