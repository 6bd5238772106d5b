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
                 "stale_sweeps", "no_sync_sweeps", "ambiguous_sweeps", "center", "last_angle",
                 "last_tc")

    def __init__(self, channel: int) -> None:
        self.channel = channel
        self.freq_hz = ROTOR_HZ[channel]
        # libsurvive keeps the nominal period as a uint32 (truncated) for the rotation counts
        self.predicted_ticks = int(TICKS_PER_SECOND / self.freq_hz)
        self.last_sync = -1          # timecode of the last accepted sync, -1 = none
        self.between_ticks = 0       # measured interval of the last two accepted syncs, 0 = none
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
        self.center = [_NAN, _NAN]   # mean plane angle per plane over recent hits, radians
        # last angle and its timecode per (sensor, plane), for the centre estimate
        self.last_angle = [[_NAN, _NAN] for _ in range(_MAX_SENSORS)]
        self.last_tc = [[0, 0] for _ in range(_MAX_SENSORS)]

    def period_ticks(self) -> float:
        """The rotor period in use: the measured one, or the nominal one if that is > 1 Hz off."""
        b = self.between_ticks
        if b > 0:
            hz = TICKS_PER_SECOND / b
            if abs(hz - self.freq_hz) <= 1.0:
                return float(b)
        return TICKS_PER_SECOND / self.freq_hz

    def _update_centers(self, tc: int) -> None:
        """Mean plane angle per plane over every sensor's last angle of the last 0.5 s, with one
        Chauvenet pass (criterion 0.5) against the first mean and deviation; 0.0 if none."""
        lim = _RECENT_TICKS
        last_angle = self.last_angle
        last_tc = self.last_tc
        for plane in (0, 1):
            vals = []
            for s in range(_MAX_SENSORS):
                a = last_angle[s][plane]
                if a == a and 0 <= tc - last_tc[s][plane] < lim:
                    vals.append(a)
            if not vals:
                self.center[plane] = 0.0
                continue
            n = len(vals)
            s1 = math.fsum(vals) if n > 64 else sum(vals)
            mean = s1 / n
            var = (sum(v * v for v in vals) - s1 * s1 / n) / n
            dev = math.sqrt(var) if var >= 0.0 else _NAN
            if dev != 0.0:
                keep = [v for v in vals if not _is_outlier(v, mean, dev, n)]
                if keep and len(keep) != n:
                    mean = sum(keep) / len(keep)
            self.center[plane] = mean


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
    """All channels of one device: ``sync()`` / ``sweep()`` return what they produce.

    ``sync(tc, channel, ootx_bit)`` returns a :class:`BaseStationCalibration` when an OOTX frame of
    that channel completes with a good CRC, else None.  ``sweep(tc, channel, sensor, half_clock)``
    returns ``(plane, angle_rad)`` or None.
    """

    __slots__ = ("channels", "bad_channel")

    def __init__(self) -> None:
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

    def sync(self, tc: int, channel: int, ootx_bit: int) -> BaseStationCalibration | None:
        ch = self.channels.get(channel)
        if ch is None:
            ch = self._ch(channel)
            if ch is None:
                return None
        last = ch.last_sync
        if last >= 0:
            delta = tc - last
            if delta < 0:
                delta = -delta
            pred = ch.predicted_ticks
            rotations = (delta + pred // 2) // pred
            skipped = rotations - 1
            delta -= pred * skipped
            err = abs(TICKS_PER_SECOND / delta - ch.freq_hz) if delta > 0 else math.inf
            if err > 1.0:
                if skipped > 10:
                    ch.last_sync = -1
                    ch.sync_resets += 1
                ch.bad_syncs += 1
                return None
            cal = None
            if skipped > 0:
                ch.skipped_syncs += skipped
                dec = ch.ootx
                for _ in range(skipped):
                    c = dec.push(-1)
                    if c is not None:
                        cal = c
            ch.between_ticks = delta
        else:
            cal = None
        ch.syncs += 1
        ch.last_sync = tc
        c = ch.ootx.push(1 if ootx_bit else 0)
        if c is not None:
            cal = c
        ch._update_centers(tc)
        return cal

    def sweep(self, tc: int, channel: int, sensor: int, half_clock: int) -> tuple[int, float] | None:
        ch = self.channels.get(channel)
        if ch is None:
            ch = self._ch(channel)
            if ch is None:
                return None
        ch.sweeps += 1
        last = ch.last_sync
        if last < 0:
            ch.no_sync_sweeps += 1
            return None
        delta = tc - last
        if delta < 0:
            delta = -delta
        t_s = delta / 48000000.0
        if half_clock:
            t_s += 0.5 / 48000000.0
        b = ch.between_ticks
        hz = TICKS_PER_SECOND / b if b > 0 else math.inf
        if abs(hz - ch.freq_hz) > 1.0:
            hz = ch.freq_hz
        rotations = delta // ch.predicted_ticks
        per_rot = 1.0 / hz
        t_s -= per_rot * rotations
        if rotations > 10:
            ch.stale_sweeps += 1
            return None
        angle = t_s / per_rot * 2.0 * _PI
        if _BORDER_LO < angle < _BORDER_HI:
            plane = self._border_plane(ch, angle)
            if plane < 0:
                ch.ambiguous_sweeps += 1
                return None
        else:
            plane = 1 if angle > _PI else 0
        out = angle - (_PLANE1_OFFSET if plane else _PLANE0_OFFSET)
        if 0 <= sensor < _MAX_SENSORS:
            ch.last_angle[sensor][plane] = out
            ch.last_tc[sensor][plane] = tc
        ch.angles += 1
        return plane, out

    @staticmethod
    def _border_plane(ch: Lh2Channel, angle: float) -> int:
        plane = 1 if angle > _PI else 0
        if _VERY_LO < angle < _VERY_HI:
            plane = -1
        c0, c1 = ch.center
        e0 = abs(angle - _PLANE0_OFFSET - c0)
        e1 = abs(angle - _PLANE1_OFFSET - c1)
        if e0 != e0:
            e0 = 1.0
        if e1 != e1:
            e1 = 1.0
        if e0 <= 0.1 or e1 <= 0.1:
            plane = 1 if e1 < e0 else 0
        return plane
