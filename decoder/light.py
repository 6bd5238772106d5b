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
``ootx_repeats``); frames with a bad CRC are counted per station (``ootx_crc_failures``).  A frame
that fails on its own may still be decoded from the repetitions of the station's broadcast, voted bit
by bit (``decoder.ootx.OotxFramer``; ``ootx_merged`` per station, ``ootx_repetitions`` kept now): its
CRC still has to pass.

Bad input never raises: an event whose time, sensor, channel or length is not an int (or lies beyond
+-2**62), an LH2 sweep of a sensor outside the device's ``sensor_count``, is counted in
``rejected_events``; an LH1 pulse of a sensor outside it in ``lh1_bad_sensor``, a channel outside
0..15 in ``lh2_bad_channel``.

**Columns.** ``push_columns(*cols)`` is the capture path: ``decoder.columns.EventColumns`` of one
device's ``pulse``, ``sync`` and ``sweep`` events (any number of batches, each in capture order;
syncs and sweeps are processed merged by ``order``, a sync first on equal keys) in, a list of
``EventColumns`` out: first always the ``angle`` columns (the fields of ``SweepAngle``; ``order``
= the order of the event that completed the angle), then, when a calibration arrived, ``ootx``
columns (``gen``, ``lighthouse``, ``calibration`` as an object array).  ``push`` (one event) and
``push_columns`` share the compiled kernels (``decoder.kernels_lh1``, ``decoder.kernels_lh2``) and
the state: events may be fed through either, in chunks of any size, with the same results.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from decoder import kernels_lh1 as K1
from decoder.columns import EventColumns
from decoder.events import Lh2Sweep, Lh2Sync, LightPulse, OotxEvent, SweepAngle
from decoder.lh1_disambiguator import Lh1Disambiguator
from decoder.lh2_angles import Lh2Processor
from decoder.ootx import BaseStationCalibration

__all__ = ["LightDecoder", "ANGLE_DTYPES"]

_EMPTY: list = []
_ERRORS = (TypeError, ValueError, OverflowError, IndexError, ZeroDivisionError)

ANGLE_DTYPES = {"gen": np.int16, "lighthouse": np.int16, "sensor": np.int16, "axis": np.int16,
                "timecode": np.int64, "angle": np.float64, "length": np.int32}
"""Column dtypes of the ``angle`` columns that ``push_columns`` returns."""


def _i64(a: np.ndarray) -> np.ndarray:
    """``a`` as a writeable C-contiguous int64 vector (the one array type the kernels take)."""
    if a.dtype == np.int64 and a.flags.c_contiguous and a.flags.writeable and a.ndim == 1:
        return a
    return np.array(a, dtype=np.int64, order="C").reshape(-1)


def _gather(batches: list[EventColumns], fields: tuple[str, ...]) -> list[np.ndarray]:
    """The ``fields`` and ``order`` of several batches of one kind as int64 columns in capture
    order (stable by ``order``)."""
    if len(batches) == 1:
        b = batches[0]
        return [_i64(b.cols[f]) for f in fields] + [_i64(b.order)]
    order = np.concatenate([np.asarray(b.order, np.int64) for b in batches])
    cols = [np.concatenate([np.asarray(b.cols[f]) for b in batches]) for f in fields]
    if len(order) > 1 and (np.diff(order) < 0).any():
        idx = np.argsort(order, kind="stable")
        order = order[idx]
        cols = [c[idx] for c in cols]
    return [_i64(c) for c in cols] + [_i64(order)]


def _empty_i64() -> np.ndarray:
    return np.zeros(0, np.int64)


class LightDecoder:
    """Per-device light processing: LH1 pulses or LH2 syncs/sweeps in, SweepAngle and OotxEvent out.

    ``sensor_count``: the device's model sensor count (its configuration's ``modelPoints``);
    ``None`` accepts sensor indices 0..31.  ``lh1_legacy`` selects the pre-2020 libsurvive LH1
    rules (see :class:`decoder.lh1_disambiguator.Lh1Disambiguator`); the default is the rules of
    libsurvive 1.x.
    """

    __slots__ = ("device", "sensor_count", "lh1", "lh2", "_cal", "_rejected",
                 "ootx_repeats", "_limit", "lh1_legacy")

    def __init__(self, device: str, sensor_count: int | None = None, *, lh1_legacy: bool = False) -> None:
        self.device = device
        self.lh1_legacy = lh1_legacy
        self.sensor_count = sensor_count
        self._limit = sensor_count if sensor_count is not None and sensor_count > 0 else 32
        self.lh1: Lh1Disambiguator | None = None
        self.lh2: Lh2Processor | None = None
        self._cal: dict[tuple[int, int], BaseStationCalibration] = {}
        self._rejected = 0
        self.ootx_repeats = 0

    # ------------------------------------------------------------------ status
    @property
    def rejected_events(self) -> int:
        """Events with a malformed field (see the module docstring)."""
        return self._rejected + (self.lh2.rejected if self.lh2 is not None else 0)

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
                    "ootx_merged": dec.framer.merged_frames if dec else 0,
                    "ootx_repetitions": dec.framer.repetitions if dec else 0,
                }
        if self.lh2 is not None:
            channels = self.lh2.channels
            for chn in sorted(channels):
                ch = channels[chn]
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
                    "ootx_merged": ch.ootx.framer.merged_frames,
                    "ootx_repetitions": ch.ootx.framer.repetitions,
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
            channels = p.channels.values()
            for k in ("syncs", "bad_syncs", "skipped_syncs", "sync_resets", "sweeps", "angles",
                      "stale_sweeps", "no_sync_sweeps", "ambiguous_sweeps"):
                c[f"lh2_{k}"] = sum(getattr(ch, k) for ch in channels)
            c["lh2_ootx_crc_failures"] = sum(ch.ootx.crc_failures for ch in channels)
            c["lh2_bad_channel"] = p.bad_channel
        return c

    # ------------------------------------------------------------------ OOTX
    def _is_new(self, gen: int, lh: int, cal: BaseStationCalibration) -> bool:
        """A calibration differing from the last one of that station (repeats are counted)."""
        key = (gen, lh)
        if self._cal.get(key) == cal:
            self.ootx_repeats += 1
            return False
        self._cal[key] = cal
        return True

    def _finish(self, gen: int, res: list) -> list:
        """Turn the processors' ``("ootx", lighthouse, cal)`` items into ``OotxEvent`` (new
        calibrations only); angles pass through."""
        out = []
        for r in res:
            if type(r) is SweepAngle:
                out.append(r)
                continue
            _, lh, cal = r
            if self._is_new(gen, lh, cal):
                out.append(OotxEvent(self.device, gen, lh, cal))
        return out

    # ------------------------------------------------------------------ one event
    def push(self, event: object) -> list:
        """One event in, the angles / calibrations it completes out (often ``[]``).

        The returned list is read-only when empty (one shared empty list is returned)."""
        k = type(event)
        try:
            if k is LightPulse:
                if type(event[1]) is not int:  # type: ignore[index]
                    self._rejected += 1
                    return _EMPTY
                d = self.lh1
                if d is None:
                    d = self._new_lh1()
                res = d.pulse(event)  # type: ignore[arg-type]
                if not res:
                    return res
                if type(res[-1]) is SweepAngle:
                    return res
                return self._finish(1, res)
            if k is Lh2Sweep:
                p = self.lh2
                if p is None:
                    p = self._new_lh2()
                return p.sweep_event(event)  # type: ignore[arg-type]
            if k is Lh2Sync:
                if type(event[1]) is not int:  # type: ignore[index]
                    self._rejected += 1
                    return _EMPTY
                p = self.lh2
                if p is None:
                    p = self._new_lh2()
                res = p.sync_event(event)  # type: ignore[arg-type]
                return self._finish(2, res) if res else res
        except _ERRORS:
            self._rejected += 1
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

    # ------------------------------------------------------------------ columns
    def push_columns(self, *cols: EventColumns) -> list[EventColumns]:
        """This device's ``pulse`` / ``sync`` / ``sweep`` columns in (each batch in capture order);
        ``[angle columns, (ootx columns)]`` out, with the state carried over as by ``push``.

        Syncs and sweeps of one call are processed merged by ``order``; several batches of one
        kind are merged by ``order`` too.  Raises ``ValueError`` for a batch of another device or
        of a kind that carries no light."""
        pulses: list[EventColumns] = []
        syncs: list[EventColumns] = []
        sweeps: list[EventColumns] = []
        for c in cols:
            if c.device != self.device:
                raise ValueError(f"columns of device {c.device!r} fed to the light decoder of {self.device!r}")
            if c.kind == "pulse":
                pulses.append(c)
            elif c.kind == "sync":
                syncs.append(c)
            elif c.kind == "sweep":
                sweeps.append(c)
            else:
                raise ValueError(f"{c.kind!r} columns carry no light")
        pulses = [c for c in pulses if len(c)]
        syncs = [c for c in syncs if len(c)]
        sweeps = [c for c in sweeps if len(c)]
        parts: list[tuple[int, np.ndarray, np.ndarray]] = []
        cals: list[tuple[int, int, int, BaseStationCalibration]] = []
        if pulses:
            d = self.lh1
            if d is None:
                d = self._new_lh1()
            rows, ang, oo = d.run(*_gather(pulses, ("timecode", "sensor", "length")))
            parts.append((1, rows, ang))
            cals.extend((o, 1, lh, cal) for o, lh, cal in oo)
        if syncs or sweeps:
            p = self.lh2
            if p is None:
                p = self._new_lh2()
            e = _empty_i64
            y = _gather(syncs, ("timecode", "channel", "ootx")) if syncs else [e(), e(), e(), e()]
            w = _gather(sweeps, ("timecode", "channel", "sensor", "half_clock")) if sweeps else [e(), e(), e(), e(), e()]
            rows, ang, oo = p.run(*y, *w)
            parts.append((2, rows, ang))
            cals.extend((o, 2, lh, cal) for o, lh, cal in oo)
        out = [self._angle_columns(parts)]
        if cals:
            new = [c for c in cals if self._is_new(c[1], c[2], c[3])]
            if new:
                if len(parts) > 1:
                    new.sort(key=lambda c: c[0])
                calib = np.empty(len(new), dtype=object)
                calib[:] = [c[3] for c in new]
                out.append(EventColumns("ootx", self.device, np.array([c[0] for c in new], np.int64), {
                    "gen": np.array([c[1] for c in new], np.int16),
                    "lighthouse": np.array([c[2] for c in new], np.int16),
                    "calibration": calib}))
        return out

    def _angle_columns(self, parts: list[tuple[int, np.ndarray, np.ndarray]]) -> EventColumns:
        parts = [p for p in parts if p[2].shape[0]]
        if not parts:
            return EventColumns("angle", self.device, np.zeros(0, np.int64),
                                {f: np.zeros(0, t) for f, t in ANGLE_DTYPES.items()})
        if len(parts) == 1:
            g, rows, ang = parts[0]
            gen = np.full(len(ang), g, np.int16)
        else:
            gen = np.concatenate([np.full(len(p[2]), p[0], np.int16) for p in parts])
            rows = np.concatenate([p[1] for p in parts], axis=1)
            ang = np.concatenate([p[2] for p in parts])
            idx = np.argsort(rows[K1.O_ORDER], kind="stable")
            gen, rows, ang = gen[idx], rows[:, idx], ang[idx]
        return EventColumns("angle", self.device, rows[K1.O_ORDER].copy(), {
            "gen": gen,
            "lighthouse": rows[K1.O_LH].astype(np.int16),
            "sensor": rows[K1.O_SENSOR].astype(np.int16),
            "axis": rows[K1.O_AXIS].astype(np.int16),
            "timecode": rows[K1.O_TC].copy(),
            "angle": ang,
            "length": rows[K1.O_LEN].astype(np.int32),
        })

    def _new_lh1(self) -> Lh1Disambiguator:
        d = self.lh1 = Lh1Disambiguator(self._limit, legacy=self.lh1_legacy, device=self.device)
        return d

    def _new_lh2(self) -> Lh2Processor:
        p = self.lh2 = Lh2Processor(self.device, self._limit)
        return p
