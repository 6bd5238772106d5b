"""Wired device reports (28de:2300 "Tracker 2018"), encoding side of ``decoder.wired`` / ``decoder.raw1``
/ ``decoder.config``.

* 0x20 IMU (52 bytes): three 17-byte slots ``int16 ax ay az gx gy gz, u32 timecode, u8 seq``; the
  device overwrites slot ``seq % 3`` with each new sample, so every report repeats the two before
  (as real trackers do; the decoder keeps only newer sequence numbers).
* 0x25 LH1 lightcap (64 bytes): 9 x ``u8 sensor, u16 length, u32 start``; unused slots sensor 0xFF.
* 0x28 raw1 (64 bytes): ``0x28, length, stream``; the stream is channel markers ``ch << 4 | 1``
  and little-endian words: SYNC ``gen << 27 | ootx << 26 | time24 << 2``, SWEEP
  ``hw << 27 | time24 << 3 | half << 2 | 0b10``.
* Feature reports 0x10 (``10 len_hi len_lo``, big-endian length of the compressed configuration)
  and 0x11 (``11 n data[n]``, n <= 62; n = 0 ends), 64 bytes each.
"""

from __future__ import annotations

import struct

IMU_SAMPLE = struct.Struct("<hhhhhhIB")
LH1_ENTRY = struct.Struct("<BHI")
RAW1_MAX = 62
LH1_SLOTS = 9


class ImuRing:
    """The three IMU slots of report 0x20."""

    def __init__(self) -> None:
        self.slots = [bytes(17)] * 3

    def report(self, raw: tuple[int, ...], tick32: int, seq: int) -> bytes:
        self.slots[seq % 3] = IMU_SAMPLE.pack(*(int(v) for v in raw), tick32 & 0xFFFFFFFF, seq & 0xFF)
        return b"\x20" + b"".join(self.slots)


def lightcap_0x25(pulses: list[tuple[int, int, int]]) -> bytes:
    """``pulses`` = [(hw_sensor, start_tick, length)] (at most 9) as one 0x25 report."""
    if len(pulses) > LH1_SLOTS:
        raise ValueError("at most 9 pulses per 0x25 report")
    b = b"\x25" + b"".join(LH1_ENTRY.pack(s, ln, st & 0xFFFFFFFF) for s, st, ln in pulses)
    b += LH1_ENTRY.pack(0xFF, 0, 0) * (LH1_SLOTS - len(pulses))
    return b


def raw1_marker(channel: int, two_on_channel: bool = False) -> int:
    return ((channel & 0xF) << 4) | (0x04 if two_on_channel else 0) | 0x01


def raw1_sync_word(tick: int, ootx: int, gen: int = 1) -> bytes:
    return struct.pack("<I", ((gen & 1) << 27) | ((ootx & 1) << 26) | ((tick & 0xFFFFFF) << 2))


def raw1_sweep_word(half_ticks: int, hw_sensor: int) -> bytes:
    """A sweep at ``half_ticks / 2`` ticks (the half-clock bit carries the .5)."""
    t = half_ticks >> 1
    return struct.pack("<I", ((hw_sensor & 0x1F) << 27) | ((t & 0xFFFFFF) << 3) | ((half_ticks & 1) << 2) | 0b10)


def raw1_stream(items: list[tuple[int, bytes]]) -> bytes:
    """Words [(channel, word)] as a stream that starts with a marker and repeats it at each change."""
    out = bytearray()
    ch = -1
    for c, w in items:
        if c != ch:
            out.append(raw1_marker(c))
            ch = c
        out += w
    return bytes(out)


def raw1_report(stream: bytes) -> bytes:
    if len(stream) > RAW1_MAX:
        raise ValueError("raw1 stream longer than 62 bytes")
    return b"\x28" + bytes([len(stream)]) + stream + bytes(RAW1_MAX - len(stream))


def config_first(blob_len: int) -> bytes:
    return bytes([0x10, (blob_len >> 8) & 0xFF, blob_len & 0xFF]) + bytes(61)


def config_chunks(blob: bytes, chunk: int = 62) -> list[bytes]:
    """The 0x11 replies carrying ``blob``, the empty terminator included."""
    out = []
    for i in range(0, len(blob), chunk):
        c = blob[i:i + chunk]
        out.append(bytes([0x11, len(c)]) + c + bytes(62 - len(c)))
    out.append(b"\x11\x00" + bytes(62))
    return out
