"""The tracking pipeline: a capture (or any event stream) in, one :class:`PoseRecord` per solve out.

Flow per device::

    events --(angles: decoder or recording)--> SweepGrouper --> SolveWindow
           --(held back until the station geometry is known)--> DeviceTracker --> PoseRecord

* **Angles.**  For a usbmon pcap the light decoder (:class:`decoder.light.LightDecoder`) turns
  pulses / syncs / sweeps into angles and OOTX.  A libsurvive recording may carry both raw light
  (``C``, ``Y``/``W`` lines) and libsurvive's own angles (``A``/``B``); ``angle_source="auto"`` uses
  the decoder's angles for a device as soon as it has raw light, else the recorded ones
  (``"decoder"`` / ``"recording"`` force one).
* **Stations**: :class:`survive_py.tracking.station_setup.StationRegistry` (OOTX, ``.json``
  companion, stations file); **geometry**: :mod:`survive_py.tracking.geometry_setup`.
* **Poses**: :class:`survive_py.tracking.device_tracker.DeviceTracker`, one per device.

Every solve gives a record, also a failed one (``status`` says why, the pose is then None): a device
without a configuration (``no_config``), a station without calibration or pose
(``no_usable_station``), too few sensors, NaN angles (dropped and counted in ``dropped``), ...
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from decoder.light import LightDecoder
from solver.pose_solver import PoseSolution, PoseSolverOptions
from solver.se3 import Transform
from solver.station_config import StationSet
from survive_py.sources.errors import CaptureWarning
from survive_py.tracking.device_tracker import DeviceTracker
from survive_py.tracking.geometry_setup import DeviceModel, GeometryOptions, GeometrySetup
from survive_py.tracking.station_setup import StationRegistry
from survive_py.tracking.sweep_grouping import TICKS_PER_SECOND, GroupingOptions, SolveWindow, SweepGrouper


@dataclass(frozen=True)
class TrackOptions:
    grouping: GroupingOptions = GroupingOptions()
    solver: PoseSolverOptions = PoseSolverOptions(sigma_rad=1e-4)
    geometry: GeometryOptions = GeometryOptions()
    motion_compensation: bool = True
    angle_source: Literal["auto", "decoder", "recording"] = "auto"
    devices: frozenset[str] | None = None  # None: every device with a configuration
    max_seconds: float | None = None  # stop after this much device time (seconds) of any device
    use_companion: bool = True  # read the capture's libsurvive .json companion


@dataclass(frozen=True)
class PoseRecord:
    """One solve of one device.

    :param timecode: the window's newest hit, 64-bit device clock, 48 MHz ticks.
    :param T_world_device: pose of the ``modelPoints`` frame in the world (None unless ``ok``).
    :param status: :class:`solver.pose_solver.PoseStatus` value, or ``"no_config"``.
    :param covariance: 6x6 of the body-frame right-perturbation tangent ``[omega (rad), v (m)]``.
    :param position_covariance_world: 3x3 (m^2) in world axes.
    :param sensors_used: lighthouse -> distinct sensors used; ``station_rms_rad``: lighthouse ->
        residual RMS (rad) of that station's inliers.
    """

    device: str
    timecode: int
    status: str
    ok: bool
    T_world_device: Transform | None = None
    covariance: np.ndarray | None = None
    position_covariance_world: np.ndarray | None = None
    residual_rms_rad: float = float("nan")
    measurements_used: int = 0
    measurements: int = 0
    sensors_used: dict[int, int] = field(default_factory=dict)
    station_rms_rad: dict[int, float] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    skipped_stations: dict[int, str] = field(default_factory=dict)
    message: str = ""

    @staticmethod
    def from_solution(w: SolveWindow, sol: PoseSolution) -> PoseRecord:
        ok = bool(sol.ok and sol.T_world_device is not None)
        return PoseRecord(w.device, int(w.timecode), sol.status.value, ok,
                          sol.T_world_device if ok else None,
                          sol.covariance if ok else None,
                          sol.position_covariance_world() if ok else None,
                          sol.residual_rms_rad, sol.measurements_used, len(w.meas), dict(sol.sensors_used),
                          dict(sol.per_station_rms_rad), dict(sol.dropped), dict(sol.skipped_stations), sol.message)


@dataclass
class _Device:
    name: str
    grouper: SweepGrouper
    model: DeviceModel | None = None
    tracker: DeviceTracker | None = None
    held: list[SolveWindow] = field(default_factory=list)
    raw_light: bool = False
    first_tc: int | None = None
    light: LightDecoder | None = None
    config: object | None = None  # decoder.config.DeviceConfig


class TrackerPipeline:
    """Tracking over an event stream (see the module docstring).

    Use :meth:`from_capture` for a file, or feed events yourself with :meth:`push` / :meth:`finish`
    (each returns the :class:`PoseRecord` it completes).  After the run, ``registry`` holds the
    stations, ``geometry`` how their poses were set, ``messages`` what went wrong.
    """

    HELD_LIMIT = 50_000  # windows held back per device while the geometry is unknown

    def __init__(self, options: TrackOptions = TrackOptions(), capture_path: str | Path | None = None,
                 loaded_stations: StationSet | None = None) -> None:
        self.options = options
        self.registry = StationRegistry(capture_path, loaded_stations, use_companion=options.use_companion)
        self.geometry = GeometrySetup(self.registry, options.geometry)
        self.devices: dict[str, _Device] = {}
        self.messages: list[str] = []
        self.stopped = False
        self.capture = None

    # ------------------------------------------------------------------ helpers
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
            self.messages.append(f"{name}: configuration has no sensor model")
            return
        d.model = DeviceModel(name, P, N if N.shape == P.shape else None, np.asarray(cfg.T_trackref_imu.R, float))
        d.tracker = DeviceTracker(P, d.model.normals, self.registry.models, self.options.solver,
                                  self.options.motion_compensation)
        self.geometry.add_device(d.model)

    def _solve(self, d: _Device, w: SolveWindow) -> PoseRecord:
        if d.tracker is None:
            return PoseRecord(w.device, int(w.timecode), "no_config", False, measurements=len(w.meas),
                              message="no device configuration (sensor model) yet")
        return PoseRecord.from_solution(w, d.tracker.update(w))

    def _windows(self, d: _Device, windows: list[SolveWindow]) -> list[PoseRecord]:
        out: list[PoseRecord] = []
        for w in windows:
            for k in w.meas.stations():
                self.registry.ensure(k, w.generation)
            if d.model is None:
                out.append(self._solve(d, w))
                continue
            became_ready = self.geometry.feed(w)
            if not self.geometry.ready:
                d.held.append(w)
                if len(d.held) > self.HELD_LIMIT:
                    out.append(self._solve(d, d.held.pop(0)))
                continue
            if became_ready:
                out.extend(self._release())
            out.append(self._solve(d, w))
        return out

    def _release(self) -> list[PoseRecord]:
        out: list[PoseRecord] = []
        for d in self.devices.values():
            held, d.held = d.held, []
            out.extend(self._solve(d, w) for w in held)
        return out

    def capture_config(self, name: str):
        """The device configuration (``decoder.config.DeviceConfig``) seen for ``name``, or None."""
        d = self.devices.get(name)
        return None if d is None else d.config

    # ------------------------------------------------------------------ events
    def _angle(self, d: _Device, ev) -> list[PoseRecord]:
        ws = d.grouper.push(ev)
        mx = self.options.max_seconds
        if ws and mx is not None:
            if d.first_tc is None:
                d.first_tc = ws[0].timecode
            if ws[-1].timecode - d.first_tc > mx * TICKS_PER_SECOND:
                self.stopped = True
                ws = [w for w in ws if w.timecode - d.first_tc <= mx * TICKS_PER_SECOND]
        return self._windows(d, ws) if ws else []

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
            self.geometry.on_imu(name, ev.timecode, ev.accel_g)
            return []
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

    def finish(self) -> list[PoseRecord]:
        """End of the stream: flush the groupers, solve the geometry from what was seen if it is
        still unknown, and solve every held-back window."""
        out: list[PoseRecord] = []
        for d in self.devices.values():
            out.extend(self._windows(d, d.grouper.flush()))
        if not self.geometry.ready and self.geometry.finish():
            pass
        out.extend(self._release())
        self.messages.extend(self.registry.messages)
        self.messages.extend(self.geometry.messages)
        return out

    def run(self, events: Iterable[object], on_progress: Callable[[], None] | None = None) -> Iterator[PoseRecord]:
        """Every pose record of an event stream, in solve order."""
        for i, ev in enumerate(events):
            yield from self.push(ev)
            if self.stopped:
                break
            if on_progress is not None and (i & 0x3FFF) == 0:
                on_progress()
        yield from self.finish()

    @staticmethod
    def from_capture(path: str | Path, options: TrackOptions = TrackOptions(),
                     loaded_stations: StationSet | None = None) -> tuple[TrackerPipeline, object]:
        """(pipeline, capture) for a capture file; iterate ``pipeline.run(capture.events())``."""
        from survive_py.pipeline import open_capture

        cap = open_capture(path, light=False)
        p = TrackerPipeline(options, path, loaded_stations)
        p.capture = cap
        return p, cap


def track_capture(path: str | Path, options: TrackOptions = TrackOptions(),
                  loaded_stations: StationSet | None = None) -> tuple[TrackerPipeline, list[PoseRecord]]:
    """Track a whole capture; (pipeline, records)."""
    p, cap = TrackerPipeline.from_capture(path, options, loaded_stations)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CaptureWarning)
        recs = list(p.run(cap.events()))
    return p, recs
