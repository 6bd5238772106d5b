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
  (``sync_resets``).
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
"""

from __future__ import annotations

import math

from decoder.events import SweepAngle
from decoder.ootx import BaseStationCalibration, OotxDecoder

__all__ = ["ROTOR_HZ", "nominal_period_ticks", "Lh2Channel", "Lh2Processor"]

TICKS_PER_SECOND = 48_000_000

ROTOR_HZ: tuple[float, ...] = (
    50.0521, 50.1567, 50.3673, 50.5796, 50.6864, 50.9014, 51.0096, 51.1182,
    51.2273, 51.6685, 52.2307, 52.6894, 52.9217, 53.2741, 53.7514, 54.1150,
)
"""Nominal rotor rate per channel, Hz."""


def nominal_period_ticks(channel: int) -> float:
    """Nominal rotor period of ``channel`` in 48 MHz ticks (e.g. channel 0: 958 999.4)."""
    return TICKS_PER_SECOND / ROTOR_HZ[channel]


_PI = math.pi
_TWO_PI = 2.0 * math.pi
_PLANE0_OFFSET = 2.0 / 3.0 * math.pi
_PLANE1_OFFSET = 4.0 / 3.0 * math.pi
_BORDER_LO = _PI * 0.9
_BORDER_HI = _PI * 1.1
_VERY_LO = _PI * 0.95
_VERY_HI = _PI * 1.05
_RECENT_TICKS = TICKS_PER_SECOND // 2
_NAN = float("nan")
_SQRT1_2 = math.sqrt(0.5)
_OUTLIER_CRITERION = 0.5
_MAX_SENSORS = 32


class Lh2Channel:
    """State of one channel as seen by one device."""

    __slots__ = ("channel", "freq_hz", "predicted_ticks", "last_sync", "between_ticks", "ootx",
                 "syncs", "bad_syncs", "skipped_syncs", "sync_resets", "sweeps", "angles",
                 "stale_sweeps", "no_sync_sweeps", "ambiguous_sweeps", "per_rot_s", "hits",
                 "snapshot", "snapshot_tc", "center", "center_tc")

    def __init__(self, channel: int) -> None:
        self.channel = channel
        self.freq_hz = ROTOR_HZ[channel]
        # libsurvive keeps the nominal period as a uint32 (truncated) for the rotation counts
        self.predicted_ticks = int(TICKS_PER_SECOND / self.freq_hz)
        self.last_sync = -1          # timecode of the last accepted sync, -1 = none
        self.between_ticks = 0       # measured interval of the last two accepted syncs, 0 = none
        self.per_rot_s = 1.0 / self.freq_hz  # rotor period in use, seconds
        self.ootx = OotxDecoder(gen=2)
        self.syncs = 0
        self.bad_syncs = 0
        self.skipped_syncs = 0
        self.sync_resets = 0
        self.sweeps = 0
        self.angles = 0
        self.stale_sweeps = 0
        self.no_sync_sweeps = 0
        self.ambiguous_sweeps = 0
        # last plane angle and its timecode per sensor, per plane: {sensor: (angle, tc)}
        self.hits: tuple[dict[int, tuple[float, int]], dict[int, tuple[float, int]]] = ({}, {})
        # the hits as they were at the last accepted sync, for the mid-rotation plane decision
        self.snapshot: tuple[dict[int, tuple[float, int]], ...] = ({}, {})
        self.snapshot_tc = -1
        self.center = (_NAN, _NAN)
        self.center_tc = -2

    def period_ticks(self) -> float:
        """The rotor period in use, ticks: the measured one, or the nominal one if that is more
        than 1 Hz off."""
        return self.per_rot_s * TICKS_PER_SECOND

    def centers(self) -> tuple[float, float]:
        """Mean plane angle per plane (radians) over every sensor's last angle in the 0.5 s before
        the last accepted sync, with one Chauvenet outlier pass (criterion 0.5) against the first
        mean and deviation, as libsurvive's ``SurviveSensorActivations_add_sync``; 0.0 for a plane
        without recent hits, NaN before the first sync."""
        if self.center_tc == self.snapshot_tc:
            return self.center
        tc = self.snapshot_tc
        res = []
        for plane in (0, 1):
            if tc < 0:
                res.append(_NAN)
                continue
            vals = [a for a, t in self.snapshot[plane].values() if 0 <= tc - t < _RECENT_TICKS]
            if not vals:
                res.append(0.0)
                continue
            n = len(vals)
            s1 = sum(vals)
            mean = s1 / n
            var = (sum(v * v for v in vals) - s1 * s1 / n) / n
            dev = math.sqrt(var) if var >= 0.0 else _NAN
            if dev != 0.0:
                keep = [v for v in vals if not _is_outlier(v, mean, dev, n)]
                if keep and len(keep) != n:
                    mean = sum(keep) / len(keep)
            res.append(mean)
        self.center = (res[0], res[1])
        self.center_tc = tc
        return self.center


def _is_outlier(v: float, mean: float, dev: float, n: int) -> bool:
    """Chauvenet's criterion as libsurvive applies it (deviation less the point's own pull)."""
    d = abs(v - mean)
    sigma = dev - d / n
    if sigma == 0.0:
        x = math.inf if d > 0.0 else _NAN
    else:
        x = d / sigma
    crit = math.erfc(x * _SQRT1_2) * n
    return crit < _OUTLIER_CRITERION


class Lh2Processor:
    """All channels of one device.

    ``sync_event(Lh2Sync)`` and ``sweep_event(Lh2Sweep)`` return ``[]`` or a list of outputs:
    ``SweepAngle`` (gen 2, ``lighthouse`` = channel, ``axis`` = plane) and
    ``("ootx", channel, BaseStationCalibration)`` when a frame completes with a good CRC.
    ``sync(tc, channel, bit)`` / ``sweep(tc, channel, sensor, half_clock)`` are the same on plain
    values (``sweep`` returns ``(plane, angle)`` or None).
    """

    __slots__ = ("channels", "bad_channel", "device")

    def __init__(self, device: str = "") -> None:
        self.device = device
        self.channels: dict[int, Lh2Channel] = {}
        self.bad_channel = 0

    def _ch(self, channel: int) -> Lh2Channel | None:
        ch = self.channels.get(channel)
        if ch is None:
            if not (0 <= channel < 16):
                self.bad_channel += 1
                return None
            ch = self.channels[channel] = Lh2Channel(channel)
        return ch

    # ------------------------------------------------------------------ syncs
    def sync_event(self, ev: tuple) -> list:
        _, tc, channel, bit, _ = ev
        ch = self.channels.get(channel)
        if ch is None:
            ch = self._ch(channel)
            if ch is None:
                return _NONE
        cal = self._sync(ch, tc, bit)
        if cal is None:
            return _NONE
        return [("ootx", channel, cal)]

    def sync(self, tc: int, channel: int, ootx_bit: int) -> BaseStationCalibration | None:
        ch = self._ch(channel)
        if ch is None:
            return None
        return self._sync(ch, tc, ootx_bit)

    def _sync(self, ch: Lh2Channel, tc: int, ootx_bit: int) -> BaseStationCalibration | None:
        last = ch.last_sync
        cal = None
        if last >= 0:
            delta = tc - last
            if delta < 0:
                delta = -delta
            pred = ch.predicted_ticks
            skipped = (delta + (pred >> 1)) // pred - 1
            delta -= pred * skipped
            err = abs(TICKS_PER_SECOND / delta - ch.freq_hz) if delta > 0 else math.inf
            if err > 1.0:
                if skipped > 10:
                    ch.last_sync = -1
                    ch.sync_resets += 1
                ch.bad_syncs += 1
                return None
            if skipped > 0:
                ch.skipped_syncs += skipped
                dec = ch.ootx
                for _ in range(skipped):
                    c = dec.push(-1)
                    if c is not None:
                        cal = c
            ch.between_ticks = delta
            ch.per_rot_s = 1.0 / (TICKS_PER_SECOND / delta)  # err <= 1 Hz: the measured period
        ch.syncs += 1
        ch.last_sync = tc
        c = ch.ootx.push(1 if ootx_bit else 0)
        if c is not None:
            cal = c
        # the plane decision near the middle uses the hits as they are now
        h0, h1 = ch.hits
        ch.snapshot = (h0.copy(), h1.copy()) if (h0 or h1) else ({}, {})
        ch.snapshot_tc = tc
        return cal

    # ------------------------------------------------------------------ sweeps
    def sweep_event(self, ev: tuple) -> list:
        _, tc, channel, sensor, _, half = ev
        ch = self.channels.get(channel)
        if ch is None:
            ch = self._ch(channel)
            if ch is None:
                return _NONE
        ch.sweeps += 1
        last = ch.last_sync
        if last < 0:
            ch.no_sync_sweeps += 1
            return _NONE
        delta = tc - last
        if delta < 0:
            delta = -delta
        t_s = delta / 48000000.0
        if half:
            t_s += 0.5 / 48000000.0
        rotations = delta // ch.predicted_ticks
        per_rot = ch.per_rot_s
        if rotations:
            if rotations > 10:
                ch.stale_sweeps += 1
                return _NONE
            t_s -= per_rot * rotations
        angle = t_s / per_rot * _TWO_PI
        if angle > _BORDER_LO and angle < _BORDER_HI:
            plane = _border_plane(ch, angle)
            if plane < 0:
                ch.ambiguous_sweeps += 1
                return _NONE
        else:
            plane = angle > _PI
        out = angle - (_PLANE1_OFFSET if plane else _PLANE0_OFFSET)
        ch.hits[plane][sensor] = (out, tc)
        ch.angles += 1
        return [_new(SweepAngle, (self.device, 2, channel, sensor, int(plane), tc, out, 0))]

    def sweep(self, tc: int, channel: int, sensor: int, half_clock: int) -> tuple[int, float] | None:
        r = self.sweep_event((self.device, tc, channel, sensor, sensor, half_clock))
        if not r:
            return None
        return r[0].axis, r[0].angle


def _border_plane(ch: Lh2Channel, angle: float) -> int:
    """Plane of a hit whose rotor angle is within 10 % of pi (-1: undecidable, dropped)."""
    plane = 1 if angle > _PI else 0
    if _VERY_LO < angle < _VERY_HI:
        plane = -1
    c0, c1 = ch.centers()
    e0 = abs(angle - _PLANE0_OFFSET - c0)
    e1 = abs(angle - _PLANE1_OFFSET - c1)
    if e0 != e0:
        e0 = 1.0
    if e1 != e1:
        e1 = 1.0
    if e0 <= 0.1 or e1 <= 0.1:
        plane = 1 if e1 < e0 else 0
    return plane


_NONE: list = []
_new = tuple.__new__
