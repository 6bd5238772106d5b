"""Per-device light processing: the one entry point the pipeline calls.

``LightDecoder(device, sensor_count).push(event)`` takes the report layer's light events of one
device in the order the device delivered them and returns what they complete:

* ``LightPulse`` (LH1 raw pulse) -> :class:`decoder.lh1_disambiguator.Lh1Disambiguator`:
  ``SweepAngle(gen=1, lighthouse=0/1 as libsurvive numbers them, axis 0 = x / 1 = y sweep)``
  once the schedule is locked, and ``OotxEvent(gen=1)`` from the sync data bits;
* ``Lh2Sync`` / ``Lh2Sweep`` -> :class:`decoder.lh2_angles.Lh2Processor`:
  ``SweepAngle(gen=2, lighthouse=channel, axis=plane 0/1)`` and ``OotxEvent(gen=2)``;
* anything else -> ``[]``.

Angles are radians (0 = straight ahead of the station; LH1: ``(t - 4.17 ms) * pi / 8.33 ms``
from the sweeping station's sync, LH2: rotor angle minus 120 deg / 240 deg), ``timecode`` is the
hit's start in 48 MHz ticks as in libsurvive's ``A`` / ``B`` lines, ``length`` (LH1) the pulse
length in ticks.  An ``OotxEvent`` is emitted each time a frame with a good CRC completes and its
content differs from the last one of that station (a repeat of the same calibration is counted in
``ootx_repeats``); frames with a bad CRC are counted per station (``ootx_crc_failures``).

Bad input never raises: a pulse with a negative or non-integer length or time, a sensor outside
the device's ``sensor_count``, a channel outside 0..15, is counted in ``rejected_events``.
"""

from __future__ import annotations

from typing import Any

from decoder.events import Lh2Sweep, Lh2Sync, LightPulse, OotxEvent, SweepAngle
from decoder.lh1_disambiguator import Lh1Disambiguator
from decoder.lh2_angles import Lh2Processor
from decoder.ootx import BaseStationCalibration

__all__ = ["LightDecoder"]

_EMPTY: list = []


class LightDecoder:
    """Per-device light processing: LH1 pulses or LH2 syncs/sweeps in, SweepAngle and OotxEvent out.

    ``sensor_count``: the device's model sensor count (its configuration's ``modelPoints``);
    ``None`` accepts sensor indices 0..31.  ``lh1_legacy`` selects the pre-2020 libsurvive LH1
    rules (see :class:`decoder.lh1_disambiguator.Lh1Disambiguator`); the default is the rules of
    libsurvive 1.x.
    """

    __slots__ = ("device", "sensor_count", "lh1", "lh2", "_cal", "rejected_events",
                 "ootx_repeats", "_limit", "lh1_legacy")

    def __init__(self, device: str, sensor_count: int | None = None, *, lh1_legacy: bool = False) -> None:
        self.device = device
        self.lh1_legacy = lh1_legacy
        self.sensor_count = sensor_count
        self._limit = sensor_count if sensor_count is not None and sensor_count > 0 else 32
        self.lh1: Lh1Disambiguator | None = None
        self.lh2: Lh2Processor | None = None
        self._cal: dict[tuple[int, int], BaseStationCalibration] = {}
        self.rejected_events = 0
        self.ootx_repeats = 0

    # ------------------------------------------------------------------ status
    @property
    def locked(self) -> bool:
        """LH1: the disambiguator is locked and confident (angles flow); LH2: a sync was accepted
        on some channel."""
        if self.lh1 is not None and self.lh1.emitting:
            return True
        if self.lh2 is not None:
            return any(ch.last_sync >= 0 for ch in self.lh2.channels.values())
        return False

    @property
    def gen(self) -> int | None:
        """1 or 2 once light of that generation was seen (2 wins if both were)."""
        if self.lh2 is not None and self.lh2.channels:
            return 2
        if self.lh1 is not None:
            return 1
        return None

    @property
    def stations(self) -> dict[str, dict[str, Any]]:
        """Base stations seen so far, keyed ``"lh1:0"``, ``"lh1:1"``, ``"lh2:ch<channel>"``."""
        out: dict[str, dict[str, Any]] = {}
        if self.lh1 is not None:
            ootx = self.lh1.ootx
            seen = sorted(set(ootx) | {k[1] for k in self._cal if k[0] == 1})
            for lh in seen:
                dec = ootx.get(lh)
                cal = self._cal.get((1, lh))
                out[f"lh1:{lh}"] = {
                    "gen": 1, "lighthouse": lh, "channel": None,
                    "mode": cal.mode if cal else None,
                    "id": cal.id if cal else None,
                    "calibration": cal.to_json_dict() if cal else None,
                    "accel_dir": list(cal.accel_dir) if cal else None,
                    "ootx_packets": dec.packets if dec else 0,
                    "ootx_crc_failures": dec.crc_failures if dec else 0,
                    "ootx_bad_sync_bits": dec.framer.bad_sync_bits if dec else 0,
                }
        if self.lh2 is not None:
            for chn in sorted(self.lh2.channels):
                ch = self.lh2.channels[chn]
                cal = self._cal.get((2, chn))
                out[f"lh2:ch{chn}"] = {
                    "gen": 2, "lighthouse": chn, "channel": chn,
                    "mode": cal.mode if cal else chn,
                    "id": cal.id if cal else None,
                    "calibration": cal.to_json_dict() if cal else None,
                    "accel_dir": list(cal.accel_dir) if cal else None,
                    "ootx_packets": ch.ootx.packets,
                    "ootx_crc_failures": ch.ootx.crc_failures,
                    "ootx_bad_sync_bits": ch.ootx.framer.bad_sync_bits,
                    "syncs": ch.syncs, "bad_syncs": ch.bad_syncs,
                    "skipped_syncs": ch.skipped_syncs, "period_ticks": ch.period_ticks(),
                }
        return out

    @property
    def counters(self) -> dict[str, int]:
        """Status counters, JSON-able."""
        c: dict[str, int] = {"rejected_events": self.rejected_events,
                             "ootx_repeats": self.ootx_repeats}
        d = self.lh1
        if d is not None:
            for k in ("ignored", "bad_sensor", "locks", "lost", "sync_errors", "rejected_hits",
                      "late_hits", "angles", "syncs", "out_of_order", "missed_bits"):
                c[f"lh1_{k}"] = getattr(d, k)
            c["lh1_ootx_crc_failures"] = sum(o.crc_failures for o in d.ootx.values())
        p = self.lh2
        if p is not None:
            for k in ("syncs", "bad_syncs", "skipped_syncs", "sync_resets", "sweeps", "angles",
                      "stale_sweeps", "no_sync_sweeps", "ambiguous_sweeps"):
                c[f"lh2_{k}"] = sum(getattr(ch, k) for ch in p.channels.values())
            c["lh2_ootx_crc_failures"] = sum(ch.ootx.crc_failures for ch in p.channels.values())
            c["lh2_bad_channel"] = p.bad_channel
        return c

    # ------------------------------------------------------------------ input
    def _finish(self, gen: int, res: list) -> list:
        """Turn the processors' ``("ootx", lighthouse, cal)`` items into ``OotxEvent`` (new
        calibrations only); angles pass through."""
        out = []
        for r in res:
            if type(r) is SweepAngle:
                out.append(r)
                continue
            _, lh, cal = r
            key = (gen, lh)
            if self._cal.get(key) == cal:
                self.ootx_repeats += 1
                continue
            self._cal[key] = cal
            out.append(OotxEvent(self.device, gen, lh, cal))
        return out

    def push(self, event: object) -> list:
        """One event in, the angles / calibrations it completes out (often ``[]``).

        The returned list is read-only when empty (one shared empty list is returned)."""
        k = type(event)
        try:
            if k is LightPulse:
                if type(event[1]) is not int:  # type: ignore[index]
                    self.rejected_events += 1  # (a non-int length raises below: counted too)
                    return _EMPTY
                d = self.lh1
                if d is None:
                    d = self._new_lh1()
                res = d.pulse(event)  # type: ignore[arg-type]
                if not res:
                    return res
                if len(res) == 1 and type(res[0]) is SweepAngle:
                    return res
                return self._finish(1, res)
            if k is Lh2Sweep:
                p = self.lh2
                if p is None:
                    p = self._new_lh2()
                if event[3] >= self._limit or type(event[1]) is not int:  # type: ignore[index]
                    self.rejected_events += 1
                    return _EMPTY
                return p.sweep_event(event)  # type: ignore[arg-type]
            if k is Lh2Sync:
                if type(event[1]) is not int:  # type: ignore[index]
                    self.rejected_events += 1
                    return _EMPTY
                p = self.lh2
                if p is None:
                    p = self._new_lh2()
                res = p.sync_event(event)  # type: ignore[arg-type]
                return self._finish(2, res) if res else res
        except (TypeError, ValueError, OverflowError, IndexError, ZeroDivisionError):
            self.rejected_events += 1
        return _EMPTY

    def push_many(self, events) -> list:
        """``push`` over an iterable of events; one list of all outputs, in order."""
        out: list = []
        push = self.push
        for ev in events:
            r = push(ev)
            if r:
                out.extend(r)
        return out

    def _new_lh1(self) -> Lh1Disambiguator:
        d = self.lh1 = Lh1Disambiguator(self._limit, legacy=self.lh1_legacy, device=self.device)
        return d

    def _new_lh2(self) -> Lh2Processor:
        p = self.lh2 = Lh2Processor(self.device)
        return p
