"""OOTX, the encoding side: a station's factory data as the payload it broadcasts (LH1 protocol 6,
33 bytes; LH2 protocol 15, 43 bytes) and as the bit stream of one bit per sync (LH1) or per rotor
turn (LH2).  Written independently of ``decoder.ootx``; the tests run one against the other.

Payload layout (little-endian, f16 = IEEE binary16), protocol reference sections 2 and 3::

    0 u16 fw_version << 6 | protocol      2 u32 id          6/8 phase0/1      10/12 tilt0/1
    14 u8 unlock_count   15 u8 hw_version (LH2: ootx_model)   16/18 curve0/1  20-22 i8 accel_dir
    23/25 gibphase0/1   27/29 gibmag0/1   31 u8 mode (LH1 0 A / 1 B / 2 C; LH2 channel)  32 u8 faults
    LH2 only: 33/35 ogeephase0/1   37/39 ogeemag0/1   41 u16 nonce

Values go through binary16, so the *effective* calibration -- the one the physics must use so that
the broadcast describes the station exactly -- is :func:`effective_calibration`.  LH1 stores the tilt
as an angle while the model uses ``tan`` of it (``solver.calibration_model``).

Bit stream: 17 zeros and a one (preamble), then the frame ``u16 length, payload, pad to even, u32
CRC32`` MSB first with a 1 after every 16 data bits; frames repeat back to back.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from decoder.ootx import PREAMBLE_ZEROS
from solver.calibration_model import CAL_FIELDS, LighthouseCalibration


def f16(x: float) -> float:
    """``x`` rounded to the nearest IEEE binary16 value (as a float)."""
    return struct.unpack("<e", struct.pack("<e", float(x)))[0]


@dataclass(frozen=True)
class OotxFields:
    """Everything a station broadcasts, already in binary16 where the payload holds half floats.
    ``ootx_tilt`` is the stored tilt (radians; LH1 the angle whose tan the model uses)."""

    generation: int
    id: int
    fw_version: int
    hw_version: int
    mode: int
    accel_dir: tuple[int, int, int]
    phase: tuple[float, float]
    ootx_tilt: tuple[float, float]
    curve: tuple[float, float]
    gibphase: tuple[float, float]
    gibmag: tuple[float, float]
    ogeephase: tuple[float, float]
    ogeemag: tuple[float, float]
    unlock_count: int = 0
    faults: int = 0
    nonce: int = 0

    def model_calibration(self) -> LighthouseCalibration:
        """The calibration the reprojection model uses for this broadcast (LH1: tan of the tilt)."""
        tilt = self.ootx_tilt
        if self.generation == 1:
            tilt = (math.tan(tilt[0]), math.tan(tilt[1]))
        return LighthouseCalibration(phase=np.array(self.phase), tilt=np.array(tilt), curve=np.array(self.curve),
                                     gibphase=np.array(self.gibphase), gibmag=np.array(self.gibmag),
                                     ogeephase=np.array(self.ogeephase), ogeemag=np.array(self.ogeemag))

    def to_dict(self) -> dict:
        return {"generation": self.generation, "id": self.id, "fw_version": self.fw_version,
                "hw_version": self.hw_version, "mode": self.mode, "accel_dir": list(self.accel_dir),
                "unlock_count": self.unlock_count, "faults": self.faults, "nonce": self.nonce,
                "ootx_tilt": list(self.ootx_tilt)}


def ootx_fields(generation: int, cal: LighthouseCalibration, *, ident: int, fw_version: int, hw_version: int,
                mode: int, accel_dir: tuple[int, int, int], nonce: int = 0) -> OotxFields:
    """The broadcast for a station whose (model-form) calibration is ``cal``, quantised to binary16."""
    def pair(name: str) -> tuple[float, float]:
        v = getattr(cal, name)
        return (f16(v[0]), f16(v[1]))

    tilt = cal.tilt
    if generation == 1:
        ootx_tilt = (f16(math.atan(tilt[0])), f16(math.atan(tilt[1])))
        og = ((0.0, 0.0), (0.0, 0.0))
    else:
        ootx_tilt = pair("tilt")
        og = (pair("ogeephase"), pair("ogeemag"))
    return OotxFields(generation, ident & 0xFFFFFFFF, fw_version & 0x3FF, hw_version & 0xFF, mode & 0xFF,
                      accel_dir, pair("phase"), ootx_tilt, pair("curve"), pair("gibphase"), pair("gibmag"),
                      og[0], og[1], nonce=nonce & 0xFFFF)


def effective_calibration(fields: OotxFields) -> LighthouseCalibration:
    return fields.model_calibration()


def payload(f: OotxFields) -> bytes:
    """The OOTX payload bytes (33 for LH1, 43 for LH2)."""
    protocol = 6 if f.generation == 1 else 15
    h = lambda v: struct.pack("<e", v)  # noqa: E731
    b = struct.pack("<HI", (f.fw_version << 6) | protocol, f.id)
    b += h(f.phase[0]) + h(f.phase[1]) + h(f.ootx_tilt[0]) + h(f.ootx_tilt[1])
    b += bytes([f.unlock_count & 0xFF, f.hw_version & 0xFF])
    b += h(f.curve[0]) + h(f.curve[1])
    b += struct.pack("<bbb", *f.accel_dir)
    b += h(f.gibphase[0]) + h(f.gibphase[1]) + h(f.gibmag[0]) + h(f.gibmag[1])
    b += bytes([f.mode & 0xFF, f.faults & 0xFF])
    if f.generation == 2:
        b += h(f.ogeephase[0]) + h(f.ogeephase[1]) + h(f.ogeemag[0]) + h(f.ogeemag[1])
        b += struct.pack("<H", f.nonce)
    return b


def frame_bits(data: bytes, *, crc: int | None = None, lead_in: int = 0) -> np.ndarray:
    """The bits a base station broadcasts for one frame of ``data`` (uint8 array): ``lead_in`` ones,
    then the preamble (17 zeros, 1), length, payload, pad and CRC32 (``crc`` overrides the correct
    one: a corrupt frame), MSB first, with a 1 sync bit after every 16 data bits.  The one OOTX
    encoder of the project (the decoder's tests use it too)."""
    n = len(data)
    c = (zlib.crc32(data) & 0xFFFFFFFF) if crc is None else crc
    body = struct.pack("<H", n) + data + (b"\x00" if n & 1 else b"") + struct.pack("<I", c)
    bits = [1] * lead_in + [0] * PREAMBLE_ZEROS + [1]
    count = 0
    for byte in body:
        for k in range(7, -1, -1):
            bits.append((byte >> k) & 1)
            count += 1
            if count % 16 == 0:
                bits.append(1)
    return np.array(bits, dtype=np.uint8)


class OotxStream:
    """An endless repetition of one frame; ``bit(k)`` is the k-th bit broadcast after power-on.
    The first preamble starts at bit ``lead_bits`` (the bits before it are the frame's tail)."""

    def __init__(self, data: bytes, lead_bits: int) -> None:
        self.bits = frame_bits(data)
        self.lead = int(lead_bits)

    def bit(self, k: int) -> int:
        n = len(self.bits)
        return int(self.bits[(k - self.lead) % n])

    def __len__(self) -> int:
        return len(self.bits)


__all__ = ["OotxFields", "ootx_fields", "payload", "frame_bits", "OotxStream", "f16", "effective_calibration",
           "CAL_FIELDS"]
