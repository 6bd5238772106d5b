"""Report layouts of wired devices (byte 0 is the report id; offsets are absolute, little-endian).

* 0x20 IMU: three 17-byte samples at 1, 18, 35: int16 ax ay az gx gy gz, u32 timecode, u8 seq.
* 0x25 LH1 lightcap (HMD, 2018 tracker): 9 x {u8 sensor, u16 length, u32 start}; sensor >= 0xFE empty.
* 0x21 LH1 lightcap (2017 tracker, wired wand): 7 x {u16 sensor, u16 length, u32 start}.
* 0x27 LH2 LFSR capture: 4 x 13-byte {u8 code (bit 7 flag, sensor in bits 0-6), u32 time, u32 data,
  u32 mask}; code 0xFF ends the list.
* 0x28 raw1 (LH2): byte 1 = length, then the raw1 stream (see ``decoder.raw1``).

The IMU and light layouts are decoded by ``decoder.kernels_usb``; the button reports (a few per
second) here.

* 0x01 on the buttons endpoint: u16 type at 1; 0x0100 input (u32 buttons at 8, int16 pad x / y at
  0x14 / 0x16, u16 trigger at 0x1A), 0x0400 battery (byte 14: bit 7 charging, bits 0-6 percent),
  0x0800 headset (u16 IPD at 12, /65536; u16 proximity at 14; on-face byte at 20).
* HMD mainboard (0bb4:2c87, 0bb4:030e) interrupt report: lens byte at 3, u16 lens separation at 4,
  button byte at 8, u16 proximity at 14, u16 IPD at 16.
"""

from __future__ import annotations

import struct

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_I16 = struct.Struct("<h")


def button_report_type(report: bytes) -> int:
    return _U16.unpack_from(report, 1)[0]


def button_input(report: bytes) -> tuple[int, float, float, float]:
    """(raw button bits, trigger 0..1, pad x, pad y in -1..1) of a 0x01/0x0100 report (needs 28 bytes)."""
    bits = _U32.unpack_from(report, 8)[0]
    pad_x = _I16.unpack_from(report, 0x14)[0] / 32768.0
    pad_y = _I16.unpack_from(report, 0x16)[0] / 32768.0
    trigger = _U16.unpack_from(report, 0x1A)[0] / 32768.0
    return bits, min(trigger, 1.0), pad_x, pad_y


def mainboard_status(report: bytes) -> tuple[int, int, int, int, int]:
    """(lens, lens_separation, button, proximity, ipd) of an HMD mainboard report (needs 18 bytes)."""
    return (report[3], _U16.unpack_from(report, 4)[0], report[8], _U16.unpack_from(report, 14)[0],
            _U16.unpack_from(report, 16)[0])


def headset_0x0800(report: bytes) -> tuple[float, int, int]:
    """(ipd / 65536, proximity, on_face) of a 0x01/0x0800 report (needs 21 bytes)."""
    return _U16.unpack_from(report, 12)[0] / 65536.0, _U16.unpack_from(report, 14)[0], report[20]
