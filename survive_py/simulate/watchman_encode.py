"""Watchman RF packets and dongle reports, encoding side of ``decoder.watchman``.

Packet (29 bytes): ``p0 = time bits 24..31, p1 = size (counts p2 and the payload), p2 = time bits
16..23``, payload, then whatever the dongle's buffer held (the previous packet's bytes, as real
dongles leave them).  Report 0x23 carries one packet, 0x24 two.

* v1 payload (trackers in raw0 / LH1 mode): IMU event ``0xE8`` + IMU block, then a raw0 light block
  (``raw0_encode``), or a light block alone.
* v2 payload (raw1 / LH2 mode): flags ``0x80`` (IMU block follows) | ``0x10`` (light follows), the
  IMU block, then a raw1 stream (marker + words, ``reports.raw1_stream``).

IMU block (13 bytes): ``u8 time bits 8..15`` + 6 x int16; the sample's time is
``time16 << 16 | lsb << 8``, so IMU sample ticks must be multiples of 256 and sit in the packet's
65536-tick window.
"""

from __future__ import annotations

import struct

PACKET_LEN = 29
PAYLOAD_MAX = PACKET_LEN - 3
IMU_BLOCK = struct.Struct("<Bhhhhhh")
V1_IMU_EVENT = 0xE8
V2_IMU = 0x80
V2_LIGHT = 0x10


def imu_block(tick: int, raw: tuple[int, ...]) -> bytes:
    if tick & 0xFF:
        raise ValueError("RF IMU sample ticks must be multiples of 256")
    return IMU_BLOCK.pack((tick >> 8) & 0xFF, *(int(v) for v in raw))


def v1_payload(imu: bytes | None, light: bytes | None) -> bytes:
    p = b""
    if imu is not None:
        p += bytes([V1_IMU_EVENT]) + imu
    if light:
        if light[0] & 0xE0 == 0xE0:
            raise ValueError("a v1 light block must not start with an event byte (sensor id >= 28)")
        p += light
    return p


def v2_payload(imu: bytes | None, light: bytes | None) -> bytes:
    flags = (V2_IMU if imu is not None else 0) | (V2_LIGHT if light else 0)
    return bytes([flags]) + (imu or b"") + (light or b"")


class PacketBuffer:
    """Builds packets, leaving the previous packet's bytes in the unused tail."""

    def __init__(self) -> None:
        self.last = bytes(PACKET_LEN)

    def packet(self, tick: int, payload: bytes) -> bytes:
        if not 0 < len(payload) <= PAYLOAD_MAX:
            raise ValueError(f"payload of {len(payload)} bytes (1..{PAYLOAD_MAX})")
        t16 = (tick >> 16) & 0xFFFF
        head = bytes([t16 >> 8, len(payload) + 1, t16 & 0xFF]) + payload
        pkt = head + self.last[len(head):]
        self.last = pkt
        return pkt


def report(packets: list[bytes]) -> bytes:
    if len(packets) == 1:
        return b"\x23" + packets[0]
    if len(packets) == 2:
        return b"\x24" + packets[0] + packets[1]
    raise ValueError("an RF report holds one or two packets")
