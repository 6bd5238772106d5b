"""OOTX: the base-station calibration that every lighthouse broadcasts one bit per sync.

Two layers, both usable on their own:

* :class:`OotxFramer` turns a stream of bits into frames.  The bit source differs per generation
  (LH1: the data bit of each sync pulse of that station, ``(acode & 2) >> 1``; LH2: the ``ootx``
  bit of each sync word of that channel, and ``-1`` = unknown for every rotation whose sync was
  missed), the framing is the same:

  - preamble: 17 zeros then a 1;
  - after it, every 17th bit is a *sync bit* that must be 1 (a 0 aborts the frame: counted in
    ``bad_sync_bits``; the framer waits for the next preamble);
  - data bits are MSB first; the frame is ``u16 LE length L``, ``L`` payload bytes, one pad byte
    if ``L`` is odd, then ``u32 LE`` CRC32 (zlib's, over the ``L`` unpadded bytes);
  - a preamble seen anywhere, also inside a frame, restarts the frame there (the stream can
    restart at any time).

  Unknown bits (``-1``: a missed sync) while no frame is open count as 0, except that one completes
  a preamble after 17 zeros; inside a frame an unknown bit is a valid sync bit and, as a data bit,
  abstains in the votes below (the frame's own CRC check keeps the value that bit had in the
  previous frame there).  ``BREAK`` marks a place where bits went missing uncounted (a lost lock).

* **Repetitions.**  A station broadcasts the same frame over and over, back to back, so one
  missed sync need not cost the frame: the framer keeps up to ``kernels_ootx.REPEATS`` repetitions
  per station (each aligned on its own preamble; a frame broken off is kept as a partial one, and
  the bits before a preamble that no frame took are mapped back as the previous repetition's tail),
  votes each data bit over the repetitions of the same length (unknown bits abstain), tries every
  completion of at most ``kernels_ootx.MAX_GUESS`` undecided bits, and gives out the merged frame
  (``OotxFrame.repetitions`` > 1) only if exactly one completion passes the CRC32: the CRC stays
  the judge.  Until a first frame of the station passed, the merge is tried while a repetition
  arrives, so a frame can be decoded as soon as the repetitions cover it; afterwards a frame that
  fails on its own is voted against the last good one (which fills its unknown bits, as libsurvive
  fills them from its previous buffer).  A frame with a wrong CRC that no merge repairs is returned
  with ``crc_ok`` False and counted in ``crc_failures``; it never raises.  The bit loop, the votes
  and the CRC checks of the merge are compiled (``decoder.kernels_ootx``); the state is bounded
  (about 13 kB per station).

* :func:`parse_calibration` turns a payload into a typed :class:`BaseStationCalibration`
  (LH1: protocol 6, 33 bytes; LH2: protocol 15, 43 bytes; offsets in the protocol reference,
  section 2 "v6 payload" and section 3 "v15 OOTX").  The half floats are IEEE binary16.

Tilt (the only field whose form differs between generations): :attr:`BaseStationCalibration.tilt`
holds the **raw OOTX value** for both generations (radians).  The reprojection models and
libsurvive's ``.json`` (``fcaltilt``) use, for LH1, ``tan`` of it; that form is
:attr:`BaseStationCalibration.tilt_model`, and :meth:`BaseStationCalibration.to_json_dict` writes
``tilt`` in that model / ``.json`` form (``solver.calibration_model.calibration_from_dict`` with
``tilt_form="model"`` reads it as is).  For LH2 both forms are the same number.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from decoder import kernels_ootx as KO

__all__ = [
    "BaseStationCalibration", "OotxFrame", "OotxFramer", "OotxDecoder", "parse_calibration",
    "half_to_float", "PREAMBLE_ZEROS", "BREAK",
]

PREAMBLE_ZEROS = 17
"""A frame starts after 17 zero bits and a one."""


_HALF = struct.Struct("<e")


def half_to_float(u16: int) -> float:
    """An IEEE binary16 bit pattern as a Python float (exact)."""
    return _HALF.unpack(struct.pack("<H", u16 & 0xFFFF))[0]


class OotxFrame(NamedTuple):
    """One complete OOTX frame: the payload (unpadded), the CRC it carried and the one computed.
    ``repetitions``: 1 for a frame as received, more for one voted from that many repetitions
    (it passed its CRC: a merged frame is never given out otherwise)."""

    payload: bytes
    crc_received: int
    crc_computed: int
    repetitions: int = 1

    @property
    def crc_ok(self) -> bool:
        return self.crc_received == self.crc_computed

    @property
    def merged(self) -> bool:
        """Voted from several repetitions (it failed on its own)."""
        return self.repetitions > 1


BREAK = KO.BREAK
"""A bit value for ``OotxFramer.push``: the stream lost its alignment here (bits went missing
without being counted as unknown); the open frame is kept as a partial repetition and the raw
bits before the mark are not joined to the ones after it."""


class OotxFramer:
    """Bits in (``push(bit)`` with 1, 0, -1 = unknown or ``BREAK``; ``push_many`` for arrays),
    :class:`OotxFrame` out.  The bit loop is compiled (``decoder.kernels_ootx.framer_run``), the
    repetitions of a frame are combined there (see that module): a frame that fails its CRC on its
    own is voted bit by bit with up to ``REPEATS`` earlier repetitions of the same length, and the
    merged frame is given out (``repetitions`` > 1) only if it passes its CRC.

    Counters: ``bits`` (all pushed), ``unknown_bits`` (-1 pushed), ``guessed_bits`` (unknown data
    bits), ``preambles``, ``bad_sync_bits`` (a 0 where a sync bit belonged, inside a frame),
    ``frames`` (complete, any CRC), ``crc_failures`` (frames given out with a bad CRC: they failed
    on their own and merged), ``overflows`` (frames whose length field ran past the buffer),
    ``merged_frames`` (good frames voted from repetitions), ``early_frames`` (of those, decoded
    before their repetition ended), ``merge_attempts``, ``ambiguous_merges`` (more than one
    completion passed the CRC: nothing given out), ``tail_bits`` (bits taken from before a
    preamble), ``breaks``; ``repetitions`` is the number of repetitions kept now.

    ``expected_length``: the payload length this station's frames have (``OotxDecoder`` gives 33
    for LH1, 43 for LH2); unknown bits of a length field are taken from it until a frame passed
    (then from that frame), else from the last length field read without unknown bits.
    """

    __slots__ = ("_st", "_buf", "_rep", "_meta", "_votes", "_ring", "_cand", "crc_failures")

    def __init__(self, expected_length: int | None = None) -> None:
        self._st = KO.new_state()
        if expected_length is not None:
            self._st[KO.F_HINT] = int(expected_length) & 0xFFFF
        self._buf, self._rep, self._meta, self._votes, self._ring, self._cand = KO.new_buffers()
        self.crc_failures = 0

    bits = property(lambda self: int(self._st[KO.F_BITS]))
    unknown_bits = property(lambda self: int(self._st[KO.F_UNKNOWN]))
    guessed_bits = property(lambda self: int(self._st[KO.F_GUESSED]))
    preambles = property(lambda self: int(self._st[KO.F_PREAMBLES]))
    bad_sync_bits = property(lambda self: int(self._st[KO.F_BAD_SYNC]))
    frames = property(lambda self: int(self._st[KO.F_FRAMES]))
    overflows = property(lambda self: int(self._st[KO.F_OVERFLOWS]))
    merged_frames = property(lambda self: int(self._st[KO.F_MERGED]))
    early_frames = property(lambda self: int(self._st[KO.F_EARLY]))
    merge_attempts = property(lambda self: int(self._st[KO.F_ATTEMPTS]))
    ambiguous_merges = property(lambda self: int(self._st[KO.F_AMBIGUOUS]))
    tail_bits = property(lambda self: int(self._st[KO.F_TAIL_BITS]))
    breaks = property(lambda self: int(self._st[KO.F_BREAKS]))
    repetitions = property(lambda self: int(self._st[KO.F_NREP]))

    @property
    def in_frame(self) -> bool:
        """True while a frame is being assembled (after a preamble)."""
        return bool(self._st[KO.F_OPEN])

    def push(self, bit: int) -> OotxFrame | None:
        """Feed one bit (1, 0, -1 for unknown, or ``BREAK``); returns a frame when one completes."""
        b = BREAK if bit == BREAK else (-1 if bit < 0 else (1 if bit else 0))
        done = self.push_many(np.array([b], np.int64))
        return done[0][1] if done else None

    def push_many(self, bits: np.ndarray, counts: np.ndarray | None = None) -> list[tuple[int, OotxFrame]]:
        """Feed ``bits[i]`` (``counts[i]`` times each, default once); returns ``(i, frame)`` for every
        frame given out, ``i`` the index of the bit that completed it (a merged frame may be given
        out before its repetition ends)."""
        bits = np.asarray(bits, np.int64)
        counts = np.ones(len(bits), np.int64) if counts is None else np.asarray(counts, np.int64)
        cap = int(counts.sum()) // 32 + 2  # a frame given out takes at least its preamble and length
        out = np.zeros((cap, KO.BUFFER_BYTES), np.uint8)
        at = np.zeros(cap, np.int64)
        reps = np.zeros(cap, np.int64)
        n = KO.framer_run(self._st, self._buf, self._rep, self._meta, self._votes, self._ring, self._cand,
                          bits, counts, out, at, reps)
        frames = []
        for k in range(n):
            row = out[k]
            length = int(row[0]) | (int(row[1]) << 8)
            padded = length + (length & 1)
            payload = row[2:2 + length].tobytes()
            crc_rx = int.from_bytes(row[2 + padded:6 + padded].tobytes(), "little")
            crc = zlib.crc32(payload) & 0xFFFFFFFF
            if crc != crc_rx:
                self.crc_failures += 1
            frames.append((int(at[k]), OotxFrame(payload, crc_rx, crc, int(reps[k]))))
        return frames


def _tuple2(a: float, b: float) -> tuple[float, float]:
    return (a, b)


@dataclass(frozen=True, slots=True)
class BaseStationCalibration:
    """A base station's factory data from its OOTX payload.

    Per-axis pairs are ``(axis 0 = x / first rotor or plane, axis 1)``.  Units: radians for phase,
    tilt, gibphase, ogeephase; curve, gibmag and ogeemag are dimensionless model coefficients.
    ``tilt`` is the raw OOTX value (radians, both generations); ``tilt_model`` is the form the
    reprojection model and libsurvive's ``.json`` use (LH1: ``tan(tilt)``; LH2: ``tilt``).
    ``accel_dir`` is the station's "up" vector in its own frame (int8 counts).
    ``mode`` is the LH1 mode (0 = A, 1 = B, 2 = C) or, for LH2, the channel (``mode_current & 0x7F``,
    0..15). ``hw_version`` is byte 15 (LH2 calls it the OOTX model). ``faults`` (``sys_faults``)
    should be 0. ``nonce`` is LH2 only (0 for LH1). ``gen`` is 1 or 2.
    """

    gen: int
    id: int
    fw_version: int
    protocol: int
    phase: tuple[float, float]
    tilt: tuple[float, float]
    curve: tuple[float, float]
    gibphase: tuple[float, float]
    gibmag: tuple[float, float]
    ogeephase: tuple[float, float]
    ogeemag: tuple[float, float]
    accel_dir: tuple[int, int, int]
    mode: int
    hw_version: int
    unlock_count: int
    faults: int = 0
    nonce: int = 0

    @property
    def channel(self) -> int:
        """LH2 channel (same number as ``mode``)."""
        return self.mode

    @property
    def tilt_model(self) -> tuple[float, float]:
        """Tilt as the reprojection model and the ``.json`` take it: LH1 ``tan(tilt)``, LH2 as is."""
        if self.gen == 1:
            return (math.tan(self.tilt[0]), math.tan(self.tilt[1]))
        return self.tilt

    def to_json_dict(self) -> dict[str, list[float]]:
        """The ``calibration`` object of ``decode`` and ``info --json``: ``phase``, ``tilt`` (model / ``.json`` form),
        ``curve``, ``gibphase``, ``gibmag``, ``ogeephase``, ``ogeemag``, each ``[axis0, axis1]``."""
        return {
            "phase": list(self.phase),
            "tilt": list(self.tilt_model),
            "curve": list(self.curve),
            "gibphase": list(self.gibphase),
            "gibmag": list(self.gibmag),
            "ogeephase": list(self.ogeephase),
            "ogeemag": list(self.ogeemag),
        }

    def to_info_dict(self) -> dict[str, Any]:
        """Everything, JSON-able: ids, versions, ``calibration`` (as :meth:`to_json_dict`),
        the raw OOTX tilt, ``accel_dir``."""
        return {
            "gen": self.gen,
            "id": self.id,
            "fw_version": self.fw_version,
            "protocol": self.protocol,
            "hw_version": self.hw_version,
            "mode": self.mode,
            "unlock_count": self.unlock_count,
            "faults": self.faults,
            "calibration": self.to_json_dict(),
            "tilt_ootx": list(self.tilt),
            "accel_dir": list(self.accel_dir),
        }


V6_LENGTH = 33
V15_LENGTH = 43


def parse_calibration(payload: bytes, gen: int | None = None) -> BaseStationCalibration:
    """Parse an OOTX payload.  ``gen`` 1 reads the v6 layout, 2 the v15 layout; ``None`` decides by
    the protocol number in the low 6 bits of the first u16 (15 = LH2, else LH1).

    Raises ``ValueError`` if the payload is shorter than its layout.
    """
    if len(payload) < 2:
        raise ValueError(f"OOTX payload of {len(payload)} bytes")
    fw_raw = payload[0] | (payload[1] << 8)
    if gen is None:
        gen = 2 if (fw_raw & 0x3F) >= 15 else 1
    need = V15_LENGTH if gen == 2 else V6_LENGTH
    if len(payload) < need:
        raise ValueError(f"OOTX payload of {len(payload)} bytes, gen {gen} needs {need}")

    def h(off: int) -> float:
        return half_to_float(payload[off] | (payload[off + 1] << 8))

    def b8(off: int) -> int:
        v = payload[off]
        return v - 256 if v > 127 else v

    ident = int.from_bytes(payload[2:6], "little")
    common: dict[str, Any] = dict(
        gen=gen, id=ident, fw_version=fw_raw >> 6, protocol=fw_raw & 0x3F,
        phase=_tuple2(h(6), h(8)), tilt=_tuple2(h(10), h(12)),
        unlock_count=payload[14], hw_version=payload[15],
        curve=_tuple2(h(16), h(18)), accel_dir=(b8(20), b8(21), b8(22)),
        gibphase=_tuple2(h(23), h(25)), gibmag=_tuple2(h(27), h(29)),
        faults=payload[32],
    )
    if gen == 2:
        return BaseStationCalibration(
            **common, mode=payload[31] & 0x7F,
            ogeephase=_tuple2(h(33), h(35)), ogeemag=_tuple2(h(37), h(39)),
            nonce=payload[41] | (payload[42] << 8),
        )
    return BaseStationCalibration(**common, mode=payload[31], ogeephase=(0.0, 0.0), ogeemag=(0.0, 0.0))


def feed_station_bits(rows: np.ndarray, decoders: dict[int, OotxDecoder], gen: int
                      ) -> list[tuple[int, int, BaseStationCalibration]]:
    """The light kernels' OOTX bit rows (station, bit, order, repeat count) into each station's
    decoder (created on first sight); ``(order, station, calibration)`` per good frame, by order."""
    out = []
    for key in np.unique(rows[0]).tolist():
        sel = rows[:, rows[0] == key]
        dec = decoders.get(key)
        if dec is None:
            dec = decoders[key] = OotxDecoder(gen=gen)
        for i, cal in dec.push_many(sel[1], sel[3]):
            out.append((int(sel[2, i]), key, cal))
    out.sort(key=lambda c: c[0])
    return out


class OotxDecoder:
    """One station's OOTX stream: bits in, :class:`BaseStationCalibration` out when a frame's CRC
    passes.  ``crc_failures`` and ``parse_errors`` count the frames that did not give one;
    ``calibration`` is the last good one; ``framer`` exposes the bit-level counters."""

    __slots__ = ("gen", "framer", "calibration", "parse_errors", "packets")

    def __init__(self, gen: int) -> None:
        self.gen = gen
        self.framer = OotxFramer(V6_LENGTH if gen == 1 else V15_LENGTH)
        self.calibration: BaseStationCalibration | None = None
        self.parse_errors = 0
        self.packets = 0

    @property
    def crc_failures(self) -> int:
        return self.framer.crc_failures

    def push(self, bit: int) -> BaseStationCalibration | None:
        done = self.push_many(np.array([-1 if bit < 0 else (1 if bit else 0)], np.int64))
        return done[0][1] if done else None

    def push_many(self, bits: np.ndarray, counts: np.ndarray | None = None
                  ) -> list[tuple[int, BaseStationCalibration]]:
        """``(i, calibration)`` for every frame with a good CRC completed by ``bits[i]``."""
        out = []
        for i, frame in self.framer.push_many(bits, counts):
            if not frame.crc_ok:
                continue
            try:
                cal = parse_calibration(frame.payload, self.gen)
            except ValueError:
                self.parse_errors += 1
                continue
            self.packets += 1
            self.calibration = cal
            out.append((i, cal))
        return out
