"""Watchman RF packets (reports 0x23 / 0x24 of the RF dongles), split into typed items.

A report 0x23 holds one 29-byte packet at offset 1, 0x24 two (offsets 1 and 30).  A packet is
``p0 = time MSB, p1 = size (counts p2), p2 = time LSB`` then the payload ``p[3 : 3 + size - 1]``;
``time16 = p0 << 8 | p2`` is bits 16..31 of the device clock.

Two payload framings exist (which one a device uses depends on the light mode, see
``decoder.device_decoder``):

* **v1** (``read_event``): a first byte with top bits 111 is an event, anything else light data.
  Event flag 0x10 = input (bits 2..0 = trigger, motion, button present; all zero = a "gen two"
  event 0xA1 from Knuckles), 0x08 = a 13-byte IMU block follows; a status event (0x10 clear) with
  bit 0 carries a battery byte and may be followed by another event.  The rest is raw0 light.
* **v2**: flags ``0bIMPL xxxx``: 0x80 IMU block, 0x40 metadata (marker 0x80 + battery, 0x20 + 1
  byte, 0x30 + 2 bytes), 0x20 input (an input-flags byte, then the v1 input layout), 0x10 light
  (raw0 or raw1 by mode).  0xE2 alone is a heartbeat.

IMU block: u8 time LSB + 6 x int16; its time is ``time16 << 16 | lsb << 8``.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

_IMU = struct.Struct("<Bhhhhhh")
_I16 = struct.Struct("<h")

PACKET_LEN = 29


class WatchmanError(ValueError):
    """A packet whose payload cannot be parsed; ``items`` holds what was parsed before."""

    def __init__(self, reason: str, items: list) -> None:
        super().__init__(reason)
        self.items = items


class RfImu(NamedTuple):
    raw: tuple[int, int, int, int, int, int]
    time32: int


class RfInput(NamedTuple):
    buttons: int | None  # raw RF button byte
    trigger: float | None  # 0..1
    pad: tuple[float, float] | None  # -1..1
    touch: int | None = None  # Knuckles touch byte
    fingers: tuple[float, float, float, float] | None = None  # middle, ring, pinky, index 0..1
    grip_force: float | None = None
    pad_force: float | None = None


class RfBattery(NamedTuple):
    percent: int
    charging: bool


class RfLight(NamedTuple):
    block: bytes
    time16: int


def split_report(report: bytes) -> list[bytes]:
    """The watchman packets of an RF report (0x23: one, 0x24: two)."""
    rid = report[0]
    if rid == 0x23:
        if len(report) < 1 + 3:
            raise WatchmanError("report 0x23 shorter than a packet header", [])
        return [report[1:1 + PACKET_LEN]]
    if rid == 0x24:
        if len(report) < 1 + PACKET_LEN + 3:
            raise WatchmanError("report 0x24 shorter than two packets", [])
        return [report[1:1 + PACKET_LEN], report[1 + PACKET_LEN:1 + 2 * PACKET_LEN]]
    raise WatchmanError(f"not an RF packet report (0x{rid:02x})", [])


def packet_payload(packet: bytes) -> tuple[int, bytes]:
    """(time16, payload) of one packet; the size byte is checked against the packet."""
    if len(packet) < 3:
        raise WatchmanError("packet shorter than its 3-byte header", [])
    size = packet[1]
    if size == 0 or 2 + size > len(packet):
        raise WatchmanError(f"packet size byte {size} does not fit {len(packet)} bytes", [])
    return (packet[0] << 8) | packet[2], packet[3:2 + size]


def _imu(p: bytes, i: int, time16: int, items: list) -> int:
    if i + 13 > len(p):
        raise WatchmanError("IMU block cut short", items)
    lsb, ax, ay, az, gx, gy, gz = _IMU.unpack_from(p, i)
    items.append(RfImu((ax, ay, az, gx, gy, gz), ((time16 << 16) | (lsb << 8)) & 0xFFFFFFFF))
    return i + 13


def _need(p: bytes, i: int, n: int, items: list, what: str) -> None:
    if i + n > len(p):
        raise WatchmanError(f"{what} cut short", items)


def _input(p: bytes, i: int, flags: int, items: list) -> int:
    if flags & 7:
        buttons = trigger = pad = None
        if flags & 1:
            _need(p, i, 1, items, "button byte")
            buttons = p[i]
            i += 1
        if flags & 4:
            _need(p, i, 1, items, "trigger byte")
            trigger = p[i] / 255.0
            i += 1
        if flags & 2:
            _need(p, i, 4, items, "trackpad")
            pad = (_I16.unpack_from(p, i)[0] / 32768.0, _I16.unpack_from(p, i + 2)[0] / 32768.0)
            i += 4
        items.append(RfInput(buttons, trigger, pad))
        return i
    _need(p, i, 1, items, "gen-two event type")
    kind = p[i]
    i += 1
    if kind != 0xA1:
        raise WatchmanError(f"unknown gen-two input event 0x{kind:02x}", items)
    _need(p, i, 7, items, "Knuckles input")
    touch = p[i]
    fingers = (p[i + 1] / 255.0, p[i + 2] / 255.0, p[i + 3] / 255.0, p[i + 4] / 255.0)
    items.append(RfInput(None, None, None, touch, fingers, p[i + 5] / 255.0, p[i + 6] / 255.0))
    return i + 7


def _battery(b: int) -> RfBattery:
    return RfBattery(int((b & 0x7F) / 0x7F * 100), bool(b & 0x80))


def parse_v1(time16: int, p: bytes) -> list:
    """Items of a v1 payload: RfImu, RfInput, RfBattery, then RfLight (raw0) for the rest."""
    items: list = []
    i = 0
    n = len(p)
    while i < n and (p[i] & 0xE0) == 0xE0:
        flags = p[i]
        i += 1
        if flags & 0x10:
            i = _input(p, i, flags, items)
        else:
            if flags & 0x06:
                raise WatchmanError(f"unknown status event 0x{flags:02x}", items)
            if flags & 1:
                _need(p, i, 1, items, "battery byte")
                items.append(_battery(p[i]))
                i += 1
                continue  # another event (or light) may follow
        if flags & 0x08:
            i = _imu(p, i, time16, items)
        break
    if i < n:
        items.append(RfLight(bytes(p[i:]), time16))
    return items


def parse_v2(time16: int, p: bytes) -> list:
    """Items of a v2 payload: RfImu, RfBattery, RfInput, then RfLight for the light block."""
    items: list = []
    if not p:
        return items
    flags = p[0]
    if flags == 0xE2:
        return items  # heartbeat
    i = 1
    if flags & 0x80:
        i = _imu(p, i, time16, items)
    if flags & 0x40:
        _need(p, i, 1, items, "metadata marker")
        marker = p[i]
        i += 1
        if marker == 0x80:
            _need(p, i, 1, items, "battery byte")
            items.append(_battery(p[i]))
            i += 1
        elif marker == 0x20:
            i += 1
        elif marker == 0x30:
            i += 2
        else:
            raise WatchmanError(f"unknown metadata marker 0x{marker:02x}", items)
    if flags & 0x20:
        _need(p, i, 1, items, "input flags")
        iflags = p[i]
        i = _input(p, i + 1, iflags, items)
    if flags & 0x10 and i < len(p):
        items.append(RfLight(bytes(p[i:]), time16))
    return items
