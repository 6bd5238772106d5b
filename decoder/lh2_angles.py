"""LH2 (SteamVR 2.0 base stations): sync and sweep events of one device to plane angles and OOTX.

Model (``src/survive_process_gen2.c`` of libsurvive, whose ``B`` lines are the oracle):

* **Channel.** Each base station sends on one channel 0..15 (its OOTX ``mode``); the FPGA's raw1
  stream (wired) and the Watchman RF framing both deliver ``(channel, timecode)`` syncs and
  ``(channel, sensor, timecode, half_clock)`` sweeps.  Here ``lighthouse`` *is* the channel.
* **Rotor period.** Nominal rotor rates ``ROTOR_HZ[channel]`` (50.05 .. 54.12 Hz); the period in
  use is the measured interval between the last two accepted syncs of that channel (after
  removing whole skipped rotations), or the nominal one when that is more than 1 Hz off.
* **Sync.** The gap to the previous accepted sync is rounded to whole nominal rotations; the
  skipped ones feed *unknown* OOTX bits (-1).  A gap more than 1 Hz off nominal after that is
  rejected (``bad_syncs``), and after more than 10 skipped rotations the channel restarts
  (``sync_resets``; the OOTX stream gets a break, ``decoder.ootx.BREAK``: the rotations until the
  next accepted sync are not counted).
* **Sweep.** ``dt = |t - last_sync|`` ticks (+0.5 if ``half_clock``), whole rotations removed
  (more than 10: dropped, ``stale_sweeps``); rotor angle ``A = 2*pi*dt/period`` in [0, 2*pi).
  The rotor carries two planes slanted +-30 deg; plane 0 hits while ``A < pi`` and plane 1 after.
  The plane angle is ``A - 2*pi/3`` (plane 0) or ``A - 4*pi/3`` (plane 1), so a sensor straight
  ahead of the station reads 0 on both planes.  Radians; the sign follows the rotor: it grows
  with time within a sweep.
* **Near the middle** (``A`` within +-10 % of pi, where the two planes' ranges meet) the plane is
  decided from the mean angle per plane that the device's recent hits from this channel show
  (recomputed at each sync from every sensor's last angle of the last 0.5 s, with one Chauvenet
  outlier pass, as libsurvive's ``SurviveSensorActivations_add_sync``): the plane whose mean lies
  within 0.1 rad of the hit wins; within +-5 % of pi a hit that matches neither is dropped
  (``ambiguous_sweeps``).

Times: 48 MHz ticks, 64-bit (already extended).  Angles: radians.

**Implementation.** The rules above are compiled: ``decoder.kernels_lh2`` (numba) over per-channel
state arrays.  :class:`Lh2Processor` owns that state, the output buffers and each channel's
:class:`decoder.ootx.OotxDecoder` (the kernels collect the OOTX bits, about 50 per second per
channel); ``sync_event`` / ``sweep_event`` feed one event, :meth:`Lh2Processor.run` whole columns,
through the same kernel steps.
"""

from __future__ import annotations

import numpy as np

from decoder import kernels_lh2 as K
from decoder.events import SweepAngle
from decoder.kernels_lh2 import ROTOR_HZ, TICKS_PER_SECOND
from decoder.ootx import BaseStationCalibration, OotxDecoder, feed_station_bits

__all__ = ["ROTOR_HZ", "nominal_period_ticks", "Lh2Channel", "Lh2Processor"]

CHUNK = 4096
"""Angles the output buffer holds per kernel call (a longer run takes several calls)."""
_BITS_CAP = 1024
_INT_LIMIT = 1 << 62  # event fields beyond this are rejected (the kernel computes in int64)


def nominal_period_ticks(channel: int) -> float:
    """Nominal rotor period of ``channel`` in 48 MHz ticks (e.g. channel 0: 958 999.4)."""
    return TICKS_PER_SECOND / ROTOR_HZ[channel]


def _field(index: int, doc: str) -> property:
    return property(lambda self: int(self._si[self.channel, index]), doc=doc)


class Lh2Channel:
    """One channel as seen by one device: a view of the processor's state (read-only) plus the
    channel's OOTX decoder."""

    __slots__ = ("channel", "ootx", "_si", "_sf")

    def __init__(self, channel: int, si: np.ndarray, sf: np.ndarray, ootx: OotxDecoder) -> None:
        self.channel = channel
        self.ootx = ootx
        self._si = si
        self._sf = sf

    last_sync = _field(K.I_LAST_SYNC, "timecode of the last accepted sync, -1 = none")
    between_ticks = _field(K.I_BETWEEN, "measured interval of the last two accepted syncs, 0 = none")
    snapshot_tc = _field(K.I_SNAP_TC, "timecode of the last accepted sync's hit snapshot, -1 = none")
    syncs = _field(K.I_SYNCS, "accepted syncs")
    bad_syncs = _field(K.I_BAD_SYNCS, "syncs more than 1 Hz off the nominal rate")
    skipped_syncs = _field(K.I_SKIPPED, "rotations whose sync was missed")
    sync_resets = _field(K.I_RESETS, "restarts after more than 10 skipped rotations")
    sweeps = _field(K.I_SWEEPS, "sweep hits seen")
    angles = _field(K.I_ANGLES, "angles emitted")
    stale_sweeps = _field(K.I_STALE, "hits more than 10 rotations after the last sync")
    no_sync_sweeps = _field(K.I_NO_SYNC, "hits before any accepted sync")
    ambiguous_sweeps = _field(K.I_AMBIGUOUS, "hits near the middle matching neither plane")

    @property
    def freq_hz(self) -> float:
        """Nominal rotor rate, Hz."""
        return ROTOR_HZ[self.channel]

    @property
    def predicted_ticks(self) -> int:
        """Nominal period truncated to ticks (libsurvive's uint32), for the rotation counts."""
        return int(K.PRED[self.channel])

    @property
    def per_rot_s(self) -> float:
        """Rotor period in use, seconds."""
        return float(self._sf[self.channel, K.F_PER_ROT])

    def period_ticks(self) -> float:
        """The rotor period in use, ticks: the measured one, or the nominal one if that is more
        than 1 Hz off."""
        return self.per_rot_s * TICKS_PER_SECOND

    def centers(self) -> tuple[float, float]:
        """Mean plane angle per plane (radians) over every sensor's last angle in the 0.5 s before
        the last accepted sync (see :func:`decoder.kernels_lh2.centers`); 0.0 for a plane without
        recent hits, NaN before the first sync."""
        c0, c1 = K.centers(self._si, self._sf, self.channel)
        return float(c0), float(c1)


class Lh2Processor:
    """All channels of one device.

    ``sync_event(Lh2Sync)`` and ``sweep_event(Lh2Sweep)`` return ``[]`` or a list of outputs:
    ``SweepAngle`` (gen 2, ``lighthouse`` = channel, ``axis`` = plane) and
    ``("ootx", channel, BaseStationCalibration)`` when a frame completes with a good CRC.
    ``sync(tc, channel, bit)`` / ``sweep(tc, channel, sensor, half_clock)`` are the same on plain
    values (``sweep`` returns ``(plane, angle)`` or None); :meth:`run` takes whole columns.
    Event fields must be ints (``TypeError`` otherwise, ``OverflowError`` beyond +-2**62).

    ``sensor_limit``: sweeps of sensors ``-1..sensor_limit-1`` are taken, others counted in
    ``rejected``; ``bad_channel`` counts events of a channel outside 0..15.
    """

    __slots__ = ("device", "si", "sf", "_ootx", "_views", "_out_i", "_out_f", "_bits")

    def __init__(self, device: str = "", sensor_limit: int = 32) -> None:
        self.device = device
        self.si, self.sf = K.new_state(sensor_limit)
        self._ootx: dict[int, OotxDecoder] = {}
        self._views: dict[int, Lh2Channel] = {}
        self._out_i = np.zeros((6, CHUNK + 1), np.int64)
        self._out_f = np.zeros(CHUNK + 1, np.float64)
        self._bits = np.zeros((4, _BITS_CAP + 2), np.int64)

    @property
    def bad_channel(self) -> int:
        return int(self.si[K.NCH, K.G_BAD_CHANNEL])

    @property
    def rejected(self) -> int:
        return int(self.si[K.NCH, K.G_REJECTED])

    @property
    def channels(self) -> dict[int, Lh2Channel]:
        """The channels seen, in the order they first appeared."""
        si = self.si
        if len(self._views) != si[K.NCH, K.G_NSEEN]:
            seen = sorted((int(si[c, K.I_SEQ]), c) for c in range(K.NCH) if si[c, K.I_PRESENT])
            self._views = {c: Lh2Channel(c, si, self.sf, self._decoder(c)) for _, c in seen}
        return self._views

    def _decoder(self, channel: int) -> OotxDecoder:
        dec = self._ootx.get(channel)
        if dec is None:
            dec = self._ootx[channel] = OotxDecoder(gen=2)
        return dec

    def _feed_bits(self, nbits: int, out: list) -> None:
        """The kernel's OOTX bits into the channels' decoders; ``(order, channel, cal)`` per
        completed frame into ``out``."""
        out.extend(feed_station_bits(self._bits[:, :nbits], self._ootx, 2))

    # ------------------------------------------------------------------ one event
    def sync_event(self, ev: tuple) -> list:
        _, tc, channel, bit, _ = ev
        _check(tc, channel, 0)
        r = K.lh2_one(self.si, self.sf, 0, tc, channel, 1 if bit else 0, 0, self._out_i, self._out_f,
                      self._bits)[0]
        if not r:
            return _NONE
        out: list = []
        self._feed_bits(r & 0xFF, out)
        return [("ootx", ch, cal) for _, ch, cal in out] if out else _NONE

    def sync(self, tc: int, channel: int, ootx_bit: int) -> BaseStationCalibration | None:
        r = self.sync_event((self.device, tc, channel, ootx_bit, 0))
        return r[-1][2] if r else None

    def sweep_event(self, ev: tuple) -> list:
        _, tc, channel, sensor, _, half = ev
        _check(tc, channel, sensor)
        r, plane, angle = K.lh2_one(self.si, self.sf, 1, tc, channel, sensor, 1 if half else 0, self._out_i,
                                    self._out_f, self._bits)
        if not r:
            return _NONE
        return [_new(SweepAngle, (self.device, 2, channel, sensor, plane, tc, angle, 0))]

    def sweep(self, tc: int, channel: int, sensor: int, half_clock: int) -> tuple[int, float] | None:
        r = self.sweep_event((self.device, tc, channel, sensor, sensor, half_clock))
        if not r:
            return None
        return r[0].axis, r[0].angle

    # ------------------------------------------------------------------ columns
    def run(self, y_tc: np.ndarray, y_ch: np.ndarray, y_bit: np.ndarray, y_ord: np.ndarray,
            w_tc: np.ndarray, w_ch: np.ndarray, w_sensor: np.ndarray, w_half: np.ndarray,
            w_ord: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
        """Syncs (``y_*``) and sweeps (``w_*``) as C-contiguous int64 columns, each in capture
        order; they are processed merged by ``order`` (a sync first on equal order).

        Returns ``(rows, angle, ootx)`` as :meth:`decoder.lh1_disambiguator.Lh1Disambiguator.run`
        (``O_LH`` = channel, ``O_AXIS`` = plane)."""
        ny, nw = len(y_tc), len(w_tc)
        si = self.si
        parts_i: list[np.ndarray] = []
        parts_f: list[np.ndarray] = []
        ootx: list = []
        i = j = 0
        while i < ny or j < nw:
            i, j = K.lh2_run(si, self.sf, y_tc, y_ch, y_bit, y_ord, w_tc, w_ch, w_sensor, w_half, w_ord, i, j,
                             self._out_i, self._out_f, self._bits)
            na = int(si[K.NCH, K.G_NOUT])
            if na:
                parts_i.append(self._out_i[:, :na].copy())
                parts_f.append(self._out_f[:na].copy())
            nb = int(si[K.NCH, K.G_NBITS])
            if nb:
                self._feed_bits(nb, ootx)
        if not parts_i:
            return np.zeros((6, 0), np.int64), np.zeros(0, np.float64), ootx
        if len(parts_i) == 1:
            return parts_i[0], parts_f[0], ootx
        return np.concatenate(parts_i, axis=1), np.concatenate(parts_f), ootx


def _check(tc: object, channel: object, x: object) -> None:
    """The kernels take int64: anything else is refused before it reaches them."""
    if type(tc) is not int or type(channel) is not int or type(x) is not int:
        raise TypeError(f"LH2 event fields {tc!r}, {channel!r}, {x!r} are not all ints")
    if not (-_INT_LIMIT < tc < _INT_LIMIT and -_INT_LIMIT < channel < _INT_LIMIT and -_INT_LIMIT < x < _INT_LIMIT):
        raise OverflowError("LH2 event field out of range")


_NONE: list = []
_new = tuple.__new__
