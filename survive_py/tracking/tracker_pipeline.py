"""The tracking pipeline: a capture (or any event stream) in, :class:`PoseRecord` values out.

Flow per device::

    batches (columns) or events --(angles: decoder or recording)--> SweepGrouper --> sweeps + windows
           --(held back until the station geometry is known)--> estimator (fusion | sweep) --> PoseRecord
    IMU samples (clipped ones left out) ----------------------------------^

* **Angles.**  For a usbmon pcap the light decoder (:class:`decoder.light.LightDecoder`) turns
  pulses / syncs / sweeps into angles and OOTX.  A libsurvive recording may carry both raw light
  (``C``, ``Y``/``W`` lines) and libsurvive's own angles (``A``/``B``); ``angle_source="auto"`` uses
  the decoder's angles for a device as soon as it has raw light, else the recorded ones
  (``"decoder"`` / ``"recording"`` force one).
* **Hits**: every closed sweep is classified (:mod:`survive_py.tracking.hit_filter`) before the
  geometry or an estimator sees it; only ``ok`` hits go on, all are kept in ``hit_log``.
* **Stations**: :class:`survive_py.tracking.station_setup.StationRegistry` (OOTX, ``.json``
  companion, stations file); **geometry**: :mod:`survive_py.tracking.station_survey` (every still
  stop of the capture, a first pass) or :mod:`survive_py.tracking.geometry_setup`.
* **Poses**: one estimator per device behind :mod:`survive_py.tracking.estimator`:
  :class:`survive_py.tracking.fusion_estimator.FusionEstimator` (default) or
  :class:`survive_py.tracking.sweep_estimator.SweepEstimator`.

Replay reads the capture's columns (:meth:`TrackerPipeline.run_capture`); a live device feeds one
event at a time (:meth:`TrackerPipeline.push`).  Every failed solve gives a record too (``status``
says why, the pose is then None): a device without a configuration (``no_config``), a station
without calibration or pose (``no_usable_station``), too few sensors, NaN angles (dropped and
counted in ``dropped``), ...
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from decoder.light import LightDecoder
from solver.pose_solver import PoseSolverOptions
from solver.station_config import StationSet
from survive_py.sources.errors import CaptureWarning
from survive_py.tracking.estimator import ESTIMATORS, Estimator
from survive_py.tracking.fusion_estimator import FusionEstimator, FusionOptions
from survive_py.tracking.geometry_setup import DeviceModel, GeometryOptions, GeometrySetup
from survive_py.tracking.hit_classifier import ClassifierOptions
from survive_py.tracking.hit_filter import HitFilter
from survive_py.tracking.hit_log import HitLog
from survive_py.tracking.pose_record import PoseRecord
from survive_py.tracking.station_monitor import MonitorOptions, StationMonitor
from survive_py.tracking.station_setup import StationRegistry
from survive_py.tracking.sweep_estimator import SweepEstimator
from survive_py.tracking.sweep_grouping import TICKS_PER_SECOND, GroupingOptions, SolveWindow, Sweep, SweepGrouper
from survive_py.tracking.tracking_events import TrackingEvent

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrackOptions:
    """:param estimator: ``fusion`` (light + IMU factor graph, the default) or ``sweep`` (one
    light-only solve per window).  :param fusion: the fusion estimator's tuning."""

    grouping: GroupingOptions = GroupingOptions()
    solver: PoseSolverOptions = PoseSolverOptions(sigma_rad=1e-4)
    geometry: GeometryOptions = GeometryOptions()
    motion_compensation: bool = True
    angle_source: Literal["auto", "decoder", "recording"] = "auto"
    devices: frozenset[str] | None = None  # None: every device with a configuration
    max_seconds: float | None = None  # stop after this much device time (seconds) of any device
    use_companion: bool = True  # read the capture's libsurvive .json companion
    estimator: Literal["fusion", "sweep"] = "fusion"
    fusion: FusionOptions = FusionOptions()
    hits: ClassifierOptions = ClassifierOptions()  # per-hit classification before the solve
    filter_hits: bool = True  # False: hits are classified and logged, but all go on to the solve
    log_hits: bool = False  # keep every hit in TrackerPipeline.hit_log (30 bytes a hit: track --hits, health)
    monitor: MonitorOptions = MonitorOptions()  # station-move detection (station_monitor.py)

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.max_seconds is not None and not (self.max_seconds > 0):
            raise ValueError(f"max_seconds must be positive, got {self.max_seconds!r}")


@dataclass
class _Device:
    name: str
    grouper: SweepGrouper
    model: DeviceModel | None = None
    estimator: Estimator | None = None
    held: list[tuple] = field(default_factory=list)  # ("imu", tc, acc, gyr, sat) / ("light", sweeps, windows)
    held_windows: int = 0
    last_imu_tc: int = 0
    imu_saturated: int = 0
    last_light_tc: int = 0
    raw_light: bool = False
    first_tc: int | None = None
    light: LightDecoder | None = None
    config: object | None = None  # decoder.config.DeviceConfig


SATURATED_COUNT = 32767
"""A raw IMU count at full scale (int16): the sensor clipped.  Such a sample is kept (its value is a
bound on the true one, nearer to it than an interpolation over the clipped stretch) and flagged to
the estimator, which widens the IMU noise over it (``FusionEstimator``)."""


def saturated_axes(raw) -> np.ndarray | None:
    """(N, 6) bool from raw counts (N, 6), the IMU's axes (accelerometer x y z, gyroscope x y z):
    at full scale (+-32767, or -32768)."""
    if raw is None:
        return None
    return np.abs(np.asarray(raw, np.int64).reshape(-1, 6)) >= SATURATED_COUNT


class TrackerPipeline:
    """Tracking over an event stream (see the module docstring).

    Use :meth:`from_capture` for a file and :meth:`run_capture` (the columnar fast path), or feed
    events yourself with :meth:`push` / :meth:`finish` (each returns the :class:`PoseRecord` values
    it completes; the live path).  After the run, ``registry`` holds the stations, ``geometry`` how
    their poses were set, ``messages`` what went wrong.
    """

    HELD_LIMIT = 50_000  # windows held back per device while the geometry is unknown
    HELD_IMU_TICKS = 2 * TICKS_PER_SECOND  # IMU kept before the oldest held window (2 s)

    def __init__(self, options: TrackOptions = TrackOptions(), capture_path: str | Path | None = None,
                 loaded_stations: StationSet | None = None) -> None:
        self.options = options
        self.registry = StationRegistry(capture_path, loaded_stations, use_companion=options.use_companion)
        self.geometry = GeometrySetup(self.registry, options.geometry)
        self.devices: dict[str, _Device] = {}
        self.messages: list[str] = []
        self.monitor = StationMonitor(self.registry.models, self._replace_station, options.monitor,
                                      lambda k: self.registry.entries[k].pose_source)
        self.events = self.monitor.events  # TrackingEvent list: station_stale (start-up), station_moved, ...
        self.geometry.events = self.events
        self.stopped = False
        self.capture = None
        self._survey = None  # the survey's result (its kept batches feed run_capture)
        self._changes: list = []  # the survey's StationChange values still to apply, in time order
        self._survey_bias: dict[str, np.ndarray] = {}  # device -> the survey's accelerometer bias (trackref, g)
        self.progress_bytes = 0  # bytes of the capture consumed (run_capture), for progress bars
        self.split_note = ""  # run_capture(workers=2) with a split planned: whether it went on two processes
        self.hit_log = HitLog()  # every hit that reached the grouper, classified (survive_py.tracking.hit_log)
        self.hit_filter = HitFilter(options.hits, self.hit_log if options.log_hits else None, options.filter_hits)

    # ------------------------------------------------------------------ helpers

    def _note(self, text: str) -> None:
        """Record ``text`` in ``messages`` and log it (the command line prints log records)."""
        self.messages.append(text)
        log.info(text)
    def _device(self, name: str) -> _Device:
        d = self.devices.get(name)
        if d is None:
            d = self.devices[name] = _Device(name, SweepGrouper(name, self.options.grouping))
        return d

    def _wanted(self, name: str) -> bool:
        return self.options.devices is None or name in self.options.devices

    def _on_config(self, name: str, cfg) -> None:
        d = self._device(name)
        d.config = cfg
        P = np.asarray(cfg.sensor_positions_m, float)
        N = np.asarray(cfg.sensor_normals, float)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
            self._note(f"{name}: configuration has no sensor model")
            return
        d.model = DeviceModel(name, P, N if N.shape == P.shape else None, np.asarray(cfg.T_trackref_imu.R, float))
        self.hit_filter.set_model(name, P)
        o = self.options
        if o.estimator == "fusion":
            d.estimator = FusionEstimator(name, P, d.model.normals, cfg.T_trackref_imu, self.registry.models,
                                          o.fusion, o.solver)
            if name in self._survey_bias:
                d.estimator.set_initial_accel_bias(self._survey_bias[name])
        else:
            d.estimator = SweepEstimator(name, P, d.model.normals, self.registry.models, o.solver,
                                         o.motion_compensation)
        d.estimator.station_monitor = self.monitor
        self.geometry.add_device(d.model)

    def _replace_station(self, lighthouse: int, T_world_station, source: str) -> None:
        """The station monitor re-solved a moved station: every estimator uses the new pose."""
        self.registry.set_pose(lighthouse, T_world_station, source)
        for d in self.devices.values():
            if d.estimator is not None and hasattr(d.estimator, "replace_station"):
                d.estimator.replace_station(lighthouse, self.registry.models[lighthouse])

    def _no_config(self, w: SolveWindow) -> PoseRecord:
        return PoseRecord.failed(w.device, int(w.timecode), "no_config", "no device configuration (sensor model) yet",
                                 len(w.meas), self.options.estimator)

    def _light(self, d: _Device, sweeps: list[Sweep], windows: list[SolveWindow],
               light_until: int | None = None) -> list[PoseRecord]:
        """Windows to the geometry; light to the estimator, or held back until the geometry is known."""
        out: list[PoseRecord] = []
        mx = self.options.max_seconds
        if windows and mx is not None:
            if d.first_tc is None:
                d.first_tc = windows[0].timecode
            limit = d.first_tc + int(mx * TICKS_PER_SECOND)
            if windows[-1].timecode > limit:
                self.stopped = True
                windows = [w for w in windows if w.timecode <= limit]
                sweeps = [s for s in sweeps if s.last <= limit]
        # per-hit classification: only ok hits go on (survive_py.tracking.hit_filter)
        sweeps, windows = self.hit_filter.apply(d.name, sweeps, windows)
        if d.model is None or d.estimator is None:
            return [self._no_config(w) for w in windows]
        became_ready = False
        for w in windows:
            for k in w.meas.stations():
                self.registry.ensure(k, w.generation)
            became_ready |= self.geometry.feed(w)
        if not self.geometry.ready:
            d.held.append(("light", sweeps, windows, light_until))
            d.held_windows += len(windows)
            while d.held_windows > self.HELD_LIMIT and d.held:
                item = d.held.pop(0)
                if item[0] == "light":
                    d.held_windows -= len(item[2])
                    out.extend(PoseRecord.failed(w.device, w.timecode, "no_usable_station",
                                                 "station geometry not known in time", len(w.meas),
                                                 self.options.estimator) for w in item[2])
            return out
        if became_ready:
            out.extend(self._release())
        while self._changes and (any(w.timecode >= self._changes[0].timecode for w in windows)
                                 or any(s.last >= self._changes[0].timecode for s in sweeps)):
            # a station the survey found moved between two stops: the light before the switch
            # with the old pose, the rest with the new one
            t = self._changes[0].timecode
            out.extend(d.estimator.on_light([s for s in sweeps if s.last < t], [w for w in windows if w.timecode < t],
                                            t - 1 if light_until is None else min(light_until, t - 1)))
            sweeps = [s for s in sweeps if s.last >= t]
            windows = [w for w in windows if w.timecode >= t]
            self._apply_change(self._changes.pop(0))
        out.extend(d.estimator.on_light(sweeps, windows, light_until))
        return out

    def _apply_change(self, ch) -> None:
        """Switch to a station's pose after a move the survey found between two stops
        (:class:`survive_py.tracking.station_change.StationChange`) and record a ``station_moved`` event."""
        self._replace_station(ch.lighthouse, ch.T_after, "survey (re-solved after it moved between stops)")
        self.events.append(TrackingEvent(
            "station_moved", int(ch.timecode), None, int(ch.lighthouse), ch.shift_m, ch.rotation_deg,
            detail="between two still stops (station survey)" + ("; which station moved is ambiguous"
                                                                 if ch.ambiguous else ""),
            extra={"source": "survey", "repaired": True, "ambiguous": bool(ch.ambiguous),
                   "last_before_tc": int(ch.last_before_tc), "first_after_tc": int(ch.first_after_tc),
                   "solved_from": ch.solved_from}))
        self._note(f"lighthouse {ch.lighthouse}: the survey's pose after its move between stops from timecode "
                   f"{ch.timecode} on ({1e3 * ch.shift_m:.1f} mm, {ch.rotation_deg:.2f} deg)")

    def _imu(self, d: _Device, tc: np.ndarray, acc: np.ndarray, gyr: np.ndarray,
             sat: np.ndarray | None = None) -> list[PoseRecord]:
        if d.model is None or d.estimator is None:
            return []
        if sat is not None and not np.any(sat):
            sat = None
        mx = self.options.max_seconds
        if mx is not None and d.first_tc is not None:
            keep = tc <= d.first_tc + int(mx * TICKS_PER_SECOND)
            if not np.all(keep):
                tc, acc, gyr = tc[keep], acc[keep], gyr[keep]
                sat = None if sat is None else sat[keep]
                if tc.size == 0:
                    return []
        if sat is None:
            self.geometry.on_imu_batch(d.name, tc, acc)
        else:  # (a clipped sample is not still: the geometry's still-run test leaves it out)
            d.imu_saturated += int(np.count_nonzero(np.any(sat, axis=1)))
            ok = ~np.any(sat, axis=1)
            self.geometry.on_imu_batch(d.name, tc[ok], acc[ok])
        if not self.geometry.ready:
            d.held.append(("imu", tc, acc, gyr, sat))
            # IMU held beyond the held light is of no use: keep at most HELD_IMU_TICKS before the
            # oldest held window (memory stays bounded when the geometry takes long or never comes)
            oldest = next((it[2][0].timecode for it in d.held if it[0] == "light" and it[2]), None)
            limit = (oldest if oldest is not None else int(tc[-1])) - self.HELD_IMU_TICKS
            while d.held and d.held[0][0] == "imu" and int(d.held[0][1][-1]) < limit:
                d.held.pop(0)
            return []
        return d.estimator.on_imu(tc, acc, gyr, sat)

    def _release(self) -> list[PoseRecord]:
        out: list[PoseRecord] = []
        for d in self.devices.values():
            held, d.held, d.held_windows = d.held, [], 0
            if d.estimator is None:
                continue
            for item in held:
                if item[0] == "imu":
                    out.extend(d.estimator.on_imu(item[1], item[2], item[3], item[4]))
                else:
                    out.extend(d.estimator.on_light(item[1], item[2], item[3]))
        return out

    def preset_geometry(self, survey) -> None:
        """Start with the stations of a :func:`survive_py.tracking.station_survey.survey_capture`
        result: their calibrations and solved poses; the geometry is then ready from the start."""
        sol = survey.solution
        src = survey.registry
        if src.generation is not None:
            self.registry.set_generation(src.generation)
        for k, e in src.entries.items():
            T = sol.T_world_station.get(k)
            ne = replace(e, T_world_station=T, pose_source=f"survey ({survey.runs} stops of {survey.device})"
                         if T is not None else "")
            self.registry.entries[k] = ne
            self.registry.models[k] = ne.model()
        g = self.geometry
        g.ready = True
        g.solution = sol
        g.solved_from = survey.device
        g.reference_timecode = survey.reference_timecode
        g.source = "solve"
        self._changes = sorted(getattr(survey, "changes", ()) or (), key=lambda c: c.timecode)
        if sol.accel_bias_device is not None:  # the fusion of that device starts its IMU bias there
            self._survey_bias[survey.device] = sol.accel_bias_device
            est = self.devices[survey.device].estimator if survey.device in self.devices else None
            if isinstance(est, FusionEstimator):
                est.set_initial_accel_bias(sol.accel_bias_device)
        self._note(f"stations solved from {survey.runs} still stops of {survey.device}{survey.note}")

    def capture_config(self, name: str):
        """The device configuration (``decoder.config.DeviceConfig``) seen for ``name``, or None."""
        d = self.devices.get(name)
        return None if d is None else d.config

    # ------------------------------------------------------------------ events (live path)
    def _angle(self, d: _Device, ev) -> list[PoseRecord]:
        ws = d.grouper.push(ev)
        return self._light(d, d.grouper.take_closed(), ws)

    def push(self, ev) -> list[PoseRecord]:
        """One decoded event; returns the pose records it completes."""
        kind = getattr(ev, "kind", None)
        name = getattr(ev, "device", None)
        if name is None or not self._wanted(name) and kind != "ootx":
            return []
        if kind == "config":
            self._on_config(name, ev.config)
            return []
        if kind == "imu":
            d = self._device(name)
            raw = getattr(ev, "raw", None)
            return self._imu(d, np.array([ev.timecode], np.int64), np.array([ev.accel_g], float),
                             np.array([ev.gyro_rad_s], float), saturated_axes([raw]) if raw is not None else None)
        if kind == "ootx":
            self.registry.on_ootx(ev)
            return []
        src = self.options.angle_source
        if kind in ("pulse", "sync", "sweep"):
            d = self._device(name)
            if src == "recording":
                return []
            d.raw_light = True
            if d.light is None:
                n = d.model.points.shape[0] if d.model is not None else None
                d.light = LightDecoder(name, n)
            out: list[PoseRecord] = []
            for lev in d.light.push(ev):
                if lev.kind == "angle":
                    out.extend(self._angle(d, lev))
                elif lev.kind == "ootx":
                    self.registry.on_ootx(lev)
            return out
        if kind == "angle":
            d = self._device(name)
            if src == "decoder" or (src == "auto" and d.raw_light):
                return []
            return self._angle(d, ev)
        return []

    # ------------------------------------------------------------------ columns (replay path)
    def push_rare(self, cols: list, objs: list) -> None:
        """Only the rare events of a batch: device configurations and OOTX calibrations (what a
        replay that skips a stretch of the capture must still see)."""
        for _, ev in objs:
            kind = getattr(ev, "kind", None)
            name = getattr(ev, "device", None)
            if kind == "config" and name is not None and self._wanted(name):
                self._on_config(name, ev.config)
            elif kind == "ootx":
                self.registry.on_ootx(ev)
        for c in cols:
            if c.kind == "ootx":
                for ev in c.events():
                    self.registry.on_ootx(ev)

    def push_batch(self, cols: list, objs: list) -> list[PoseRecord]:
        """One batch of :meth:`survive_py.pipeline.Capture.batches` (decoded with light): the rare
        events first (configurations, OOTX), then per device its IMU and angle columns."""
        out: list[PoseRecord] = []
        light_seen: set[str] = set()
        self.push_rare(cols, objs)
        for c in cols:
            if not len(c) or not self._wanted(c.device):
                continue
            if c.kind == "imu":
                d = self._device(c.device)
                tc, acc, gyr = c.cols["timecode"], c.cols["accel_g"], c.cols["gyro_rad_s"]
                raw = c.cols.get("raw")
                sat = saturated_axes(raw) if raw is not None and len(raw) else None
                out.extend(self._imu(d, tc, acc, gyr, sat))
                d.last_imu_tc = max(d.last_imu_tc, int(c.cols["timecode"][-1]))
            elif c.kind == "angle":
                d = self._device(c.device)
                k = c.cols
                ws, sw = d.grouper.push_columns(k["timecode"], k["lighthouse"], k["axis"], k["sensor"], k["angle"],
                                                k["gen"])
                d.last_light_tc = max(d.last_light_tc, int(k["timecode"].max()))
                light_seen.add(c.device)
                out.extend(self._light(d, sw, ws, self._light_until(d)))
        for name, d in self.devices.items():  # a stretch with IMU but no light: dark up to a margin
            if name not in light_seen and d.last_imu_tc > 0 and d.estimator is not None:
                out.extend(self._light(d, [], [], self._light_until(d)))
        return out

    DARK_MARGIN_TICKS = 2_400_000  # 50 ms: light decoding may lag the IMU by less than this

    def _light_until(self, d: _Device) -> int:
        """Device time up to which every sweep has been delivered (see FusionEstimator.on_light)."""
        open_from = d.grouper.open_since()
        seen = max(d.last_light_tc, d.last_imu_tc - self.DARK_MARGIN_TICKS)
        return seen if open_from is None else min(seen, open_from - 1)

    def finish(self) -> list[PoseRecord]:
        """End of the stream: flush the groupers, solve the geometry from what was seen if it is
        still unknown, release every held-back stretch, and let the estimators finish."""
        out = self.finish_tracking()
        self.final_messages()
        return out

    def finish_tracking(self) -> list[PoseRecord]:
        """The records :meth:`finish` completes: the groupers flushed, held light released, the
        estimators finished."""
        out: list[PoseRecord] = []
        for d in self.devices.values():
            ws, sw = d.grouper.flush_sweeps()
            if ws or sw:
                out.extend(self._light(d, sw, ws))
        if not self.geometry.ready:
            self.geometry.finish()
        out.extend(self._release())
        for d in self.devices.values():
            if d.estimator is not None:
                out.extend(d.estimator.finish())
        return out

    def final_messages(self) -> None:
        """The end-of-run notes of the stations, the geometry, the monitor and clipped IMUs, into ``messages``."""
        self.messages.extend(self.registry.messages)
        self.messages.extend(self.geometry.messages)
        self.messages.extend(self.monitor.messages)
        for d in self.devices.values():
            if d.imu_saturated:
                self._note(f"{d.name}: {d.imu_saturated} IMU samples at full scale (clipped): the IMU's noise "
                           f"is widened over them")

    def run(self, events: Iterable[object], on_progress: Callable[[], None] | None = None) -> Iterator[PoseRecord]:
        """Every pose record of an event stream (one event at a time: the live path)."""
        for i, ev in enumerate(events):
            yield from self.push(ev)
            if self.stopped:
                break
            if on_progress is not None and (i & 0x3FFF) == 0:
                on_progress()
        yield from self.finish()

    def run_capture(self, cap, on_progress: Callable[[], None] | None = None, workers: int = 1
                    ) -> Iterator[PoseRecord]:
        """Every pose record of a capture opened with light decoding (the columnar fast path).  With
        the fusion estimator's ``low_latency`` output the capture is fed one event at a time in
        capture order, as a live device would be (a prediction at every IMU sample, each keyframe as
        soon as its sweep closes).  ``workers=2``: a long enough capture's second half is tracked by
        a second process at the same time (:mod:`survive_py.tracking.split_replay`; ``split_note``
        then says how it went)."""
        if self.options.estimator == "fusion" and self.options.fusion.output == "low_latency":
            yield from self.run(cap.events(), on_progress)
            return
        res = self._survey
        if workers >= 2 and (res is None or res.batches is None):
            from survive_py.tracking import split_replay

            plan = None if split_replay.eligible(self, res) else split_replay.plan_for(self, res)
            if plan is not None:
                self._survey = None
                yield from split_replay.run_split(self, cap, plan, on_progress)
                return
        if res is not None and res.batches is not None:  # decoded once, by the survey
            self._survey = None
            for cols, objs, nbytes in res.batches:
                yield from self.push_batch(cols, objs)
                self.progress_bytes = nbytes
                if on_progress is not None:
                    on_progress()
                if self.stopped:
                    break
            cap.fault, cap.router = res.capture.fault, res.capture.router
            yield from self.finish()
            return
        for cols, objs in cap.batches():
            yield from self.push_batch(cols, objs)
            self.progress_bytes = cap.bytes_read
            if on_progress is not None:
                on_progress()
            if self.stopped:
                break
        yield from self.finish()

    def survey(self, path: str | Path, loaded_stations: StationSet | None = None, on_progress=None) -> bool:
        """Solve the stations from all still stops of the capture first (``GeometryOptions.survey``,
        only when the geometry is to be solved from the capture); True if that gave the geometry.
        The survey's decoded batches (when it kept them) then feed :meth:`run_capture`."""
        if not self.options.geometry.survey or self.geometry.source != "solve":
            return False
        from survive_py.tracking.station_survey import survey_capture

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CaptureWarning)
            res = survey_capture(path, self.options, loaded_stations, on_progress)
        self._survey = res
        if res.solution is None:
            return False
        self.preset_geometry(res)
        return True

    @staticmethod
    def from_capture(path: str | Path, options: TrackOptions = TrackOptions(),
                     loaded_stations: StationSet | None = None) -> tuple[TrackerPipeline, object]:
        """(pipeline, capture) for a capture file; iterate ``pipeline.run_capture(capture)``.  The
        capture decodes light unless ``angle_source="recording"`` (a recording's own angle lines)."""
        from survive_py.pipeline import open_capture

        cap = open_capture(path, light=options.angle_source != "recording")
        p = TrackerPipeline(options, path, loaded_stations)
        p.capture = cap
        return p, cap


def track_capture(path: str | Path, options: TrackOptions = TrackOptions(),
                  loaded_stations: StationSet | None = None) -> tuple[TrackerPipeline, list[PoseRecord]]:
    """Track a whole capture; (pipeline, records)."""
    p, cap = TrackerPipeline.from_capture(path, options, loaded_stations)
    p.survey(path, loaded_stations)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CaptureWarning)
        recs = list(p.run_capture(cap))
    return p, recs
