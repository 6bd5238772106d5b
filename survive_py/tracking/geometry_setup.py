"""Base-station geometry for a tracking run: when to solve it, from which windows, in which world.

The stations' poses come from one of (``GeometryOptions.source``):

* ``"solve"`` - solved from the capture with :func:`solver.geometry.solve_station_geometry`;
* ``"companion"`` - the capture's libsurvive ``.json`` (``PositionSet`` 1; libsurvive's world);
* ``"file"`` - a survive-py stations file (``--load-stations``; its world);
* ``"auto"`` (default) - a stations file if given, else solved from the capture.

Poses taken from a file or a ``.json`` are checked against the capture's first static stretch with
:func:`solver.geometry.check_and_resolve_moved_stations`; a station that no longer fits is re-solved
with the others held fixed, with a ``StationMovedWarning``.

**When.**  Until the geometry is known, solve windows are held back (per device) and replayed once
it is.  A device is *static* while its angles stay put: the median absolute change, over the
sensors it shares with the first window of the current static run, is below ``static_tol_rad``
(1 mrad ~ 3 mm at 3 m).  A station whose angles jump while the others' stay is recorded as moved
(``station_jumps``, :meth:`GeometrySetup._station_jump`).  The geometry is solved from the first static run of
``min_static_windows`` windows (600: ~10 s of LH1, ~6 s of LH2 with two stations; the windows before are held, not lost) of any device, as one merged device pose
(``static=True``) with the accelerometer's mean "up" (IMU frame rotated into the ``modelPoints``
frame by the configuration's ``T_trackref_imu``).  If no device has been still for that long after
``max_wait_s`` of device time (or at the end of the capture), the last windows are used with one
device pose each (``static=False``, a slowly moving device).

**Later stations.**  A station whose calibration arrives late (LH2 OOTX takes ~10 s) or that was not
seen at the start is solved as soon as ``min_late_windows`` recent windows of a device saw it next to
posed stations: those are held fixed and define the world.

**World** (:class:`solver.geometry.WorldFrameSpec`): z up (accelerometer), origin and heading
``device_start`` (default: the device frame in the first geometry sample, +x its horizontal
x axis) or ``first_station``; with ``align="libsurvive"`` the solved stations are then moved
rigidly onto libsurvive's world of the ``.json`` companion (mean over the common stations).
"""

from __future__ import annotations

import logging
import statistics
import warnings
from collections import deque
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from solver.geometry import (GeometrySample, GeometrySolution, StationMovedWarning, WorldFrameSpec,
                             check_and_resolve_moved_stations, solve_station_geometry)
from solver.measurements import StationModel
from solver.still_span import still_span
from survive_py.tracking.station_setup import StationRegistry, alignment_to, apply_stale_check
from survive_py.tracking.sweep_grouping import TICKS_PER_SECOND, SolveWindow

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GeometryOptions:
    source: Literal["auto", "solve", "companion", "file"] = "auto"
    world: WorldFrameSpec = WorldFrameSpec()
    align: Literal["none", "libsurvive"] = "none"
    min_static_windows: int = 600
    max_samples: int = 300
    static_tol_rad: float = 1e-3
    max_wait_s: float = 12.0
    min_sensors: int = 4
    min_late_windows: int = 30
    sigma_rad: float = 1e-4
    gravity_sigma_rad: float = 2e-3
    check_moved: bool = True
    survey: bool = True
    min_survey_windows: int = 40
    max_survey_runs: int = 24
    survey_windows_per_run: int = 80
    # the survey's stops by the accelerometer (solver.still_span): each stop's "up" and merged light
    # from its part at rest only (a stop found by the light reaches ~0.1-0.3 s into the moves around it)
    level_from_rest: bool = True
    # the survey solves the accelerometer's bias (g, device frame) with the stops, with this prior
    # sigma: stops in several attitudes tell it from the world's tilt (solver.geometry_solve); None: not
    accel_bias_sigma_g: float | None = 0.05

    def __post_init__(self) -> None:
        v = self.accel_bias_sigma_g
        if v is not None and not (np.isfinite(v) and v > 0):
            raise ValueError(f"GeometryOptions.accel_bias_sigma_g must be positive and finite or None, got {v!r}")


class RunRest(NamedTuple):
    """A still run's accelerometer (trackref frame, g): ``mean`` over the whole run; ``rest_mean``
    over its part at rest and ``span`` that part's (first, last) ticks (:func:`solver.still_span.still_span`;
    None without ``level_from_rest``, or when not found)."""

    mean: np.ndarray | None
    rest_mean: np.ndarray | None = None
    span: tuple[int, int] | None = None

    def up(self) -> np.ndarray | None:
        """The run's "up": from its part at rest when that was found, else from all of it."""
        return self.rest_mean if self.span is not None else self.mean


IMU_KEEP_TICKS = 30 * TICKS_PER_SECOND
"""IMU samples kept for the still-stretch gravity estimate: the last 30 s (48 MHz ticks)."""


@dataclass
class DeviceModel:
    """What the geometry and the trackers need of a device (``modelPoints`` frame, metres)."""

    name: str
    points: np.ndarray
    normals: np.ndarray | None
    R_trackref_imu: np.ndarray


@dataclass
class _DeviceState:
    model: DeviceModel
    run: list[SolveWindow] = field(default_factory=list)  # current static run
    ref: dict[tuple[int, int, int], float] = field(default_factory=dict)
    recent: deque = field(default_factory=lambda: deque(maxlen=240))
    imu: deque = field(default_factory=deque)  # (timecodes, accel trackref (n, 3)) chunks, the last IMU_KEEP_TICKS
    first_tc: int | None = None
    best_run: list[SolveWindow] = field(default_factory=list)  # the longest still run seen so far
    runs: list[list[SolveWindow]] = field(default_factory=list)  # finished still runs (see keep_runs)
    # each finished run's accelerometer (RunRest), keyed by its first window's timecode: taken when the
    # run ends, because the IMU buffer keeps only the last IMU_KEEP_TICKS
    run_accel: dict[int, RunRest] = field(default_factory=dict)
    # (ticks, stations) that moved while the device stayed put (see GeometrySetup._station_jump)
    station_jumps: list[tuple[int, list[int]]] = field(default_factory=list)
    jump_candidate: tuple | None = None  # (ticks, angles before, windows since) until confirmed or not
    jump_history: deque = field(default_factory=deque)  # (ticks, angles) of the last JUMP_SPAN_TICKS


JUMP_SPAN_TICKS = 2_400_000
"""A station's jump is judged against the angles about 50 ms (48 MHz ticks) before, and those against
the 50 ms before them (a step from rest)."""


def _at(hist: deque, tc: int) -> dict:
    """The newest angles in ``hist`` ((ticks, angles) oldest first) at or before ``tc`` (else the oldest)."""
    best = hist[0][1]
    for t, ka in hist:
        if t > tc:
            break
        best = ka
    return best


def _key_angles(w: SolveWindow) -> dict[tuple[int, int, int], float]:
    m = w.meas
    ok = np.isfinite(m.angle)
    # (tolist() first: Python ints and floats at once, 3x faster than converting numpy scalars)
    return dict(zip(zip(m.station[ok].tolist(), m.axis[ok].tolist(), m.sensor[ok].tolist()), m.angle[ok].tolist()))


class GeometrySetup:
    """Decides when and how the station poses are set (see the module docstring)."""

    def __init__(self, registry: StationRegistry, options: GeometryOptions = GeometryOptions()) -> None:
        self.registry = registry
        self.options = options
        self.devices: dict[str, _DeviceState] = {}
        self.ready = False
        self.solution: GeometrySolution | None = None
        self.solved_from: str | None = None
        self.reference_timecode: int | None = None  # device time of geometry sample 0 (the world's origin)
        self.messages: list[str] = []
        self.keep_runs = False  # the station survey keeps every finished still run
        self.events: list = []  # TrackingEvent (station_stale) of the start-up check; the pipeline shares its list
        self._late_failed: dict[int, int] = {}
        self._late_wait: dict[int, int] = {}
        src = options.source
        if src == "auto":
            has_poses = registry.loaded is not None and any(r.T_world_station is not None
                                                            for r in registry.loaded.stations)
            src = "file" if has_poses else "solve"
        self.source = src
        registry.use_companion_poses = src == "companion"

    # ------------------------------------------------------------------ inputs

    def _note(self, text: str) -> None:
        """Record ``text`` in ``messages`` and log it (the command line prints log records)."""
        self.messages.append(text)
        log.info(text)
    def add_device(self, model: DeviceModel) -> None:
        self.devices[model.name] = _DeviceState(model)

    def on_imu(self, device: str, timecode: int, accel_imu) -> None:
        d = self.devices.get(device)
        if d is None:
            return
        a = np.asarray(accel_imu, float)
        if a.shape == (3,) and np.all(np.isfinite(a)):
            self._keep_imu(d, np.array([int(timecode)], np.int64), (d.model.R_trackref_imu @ a)[None, :])

    @staticmethod
    def _keep_imu(d: _DeviceState, tc: np.ndarray, a: np.ndarray) -> None:
        if len(tc) == 0:
            return
        d.imu.append((tc, a))
        newest = int(tc[-1])
        while d.imu and newest - int(d.imu[0][0][-1]) > IMU_KEEP_TICKS:
            d.imu.popleft()

    def on_imu_batch(self, device: str, timecode: np.ndarray, accel_imu: np.ndarray) -> None:
        """IMU samples as arrays: (N,) ticks and (N, 3) specific force in g, IMU frame."""
        d = self.devices.get(device)
        if d is None or len(timecode) == 0:
            return
        a = np.asarray(accel_imu, float).reshape(-1, 3)
        ok = np.all(np.isfinite(a), axis=1)
        self._keep_imu(d, np.asarray(timecode, np.int64)[ok], a[ok] @ d.model.R_trackref_imu.T)

    def _static_update(self, d: _DeviceState, w: SolveWindow) -> None:
        ka = _key_angles(w)
        if not d.run:
            d.run, d.ref = [w], ka
            return
        common = [k for k in ka if k in d.ref]
        if len(common) < 3:
            return  # cannot tell; neither extends nor breaks the run
        dev = float(statistics.median([abs(ka[k] - d.ref[k]) for k in common]))  # (np.median: 30 us a call)
        tol = self.options.static_tol_rad
        self._station_jump(d, w, ka, tol)
        if dev <= tol:
            d.run.append(w)
            for k, v in ka.items():
                d.ref.setdefault(k, v)
            if len(d.run) > 4 * self.options.max_samples:
                del d.run[: len(d.run) - 4 * self.options.max_samples]
        else:
            if len(d.run) > len(d.best_run):
                d.best_run = d.run
            if self.keep_runs and len(d.run) >= self.options.min_survey_windows:
                d.runs.append(d.run)
                key = int(d.run[0].timecode)
                d.run_accel[key] = self._run_rest(d, key, int(d.run[-1].timecode))
                if len(d.runs) > 2 * self.options.max_survey_runs:  # bounded: drop the shortest
                    dropped = min(d.runs, key=len)
                    d.runs.remove(dropped)
                    d.run_accel.pop(int(dropped[0].timecode), None)
            d.run, d.ref = [w], ka

    def run_rest(self, d: _DeviceState, run: list[SolveWindow]) -> RunRest:
        """The accelerometer of a still run (:class:`RunRest`): a finished run's was kept when it ended
        (the IMU buffer keeps only the last IMU_KEEP_TICKS); the current run's comes from the IMU buffer."""
        key = int(run[0].timecode)
        if key in d.run_accel:
            return d.run_accel[key]
        return self._run_rest(d, key, int(run[-1].timecode))

    @staticmethod
    def rest_windows(run: list[SolveWindow], span: tuple[int, int] | None) -> list[SolveWindow]:
        """The windows of a still run within ``span`` (ticks, its part at rest; the whole run when that
        is None or would keep fewer than half of its windows)."""
        if span is None:
            return run
        kept = [w for w in run if span[0] <= w.timecode <= span[1]]
        return kept if 2 * len(kept) >= len(run) else run

    def _run_rest(self, d: _DeviceState, t0: int, t1: int) -> RunRest:
        """:meth:`run_rest` of [t0, t1] (ticks) from the IMU buffer."""
        tc, a = self._imu_between(d, t0, t1)
        mean = np.mean(a, axis=0) if len(a) else None
        if not self.options.level_from_rest or mean is None:
            return RunRest(mean)
        res = still_span(tc, a)
        if res is None:
            return RunRest(mean)
        return RunRest(mean, res[2], (res[0], res[1]))

    @staticmethod
    def _station_jump(d: _DeviceState, w: SolveWindow, ka: dict, tol: float) -> None:
        """One station's angles jump (median change over ~50 ms > 3 ``tol``) while another's stay
        (<= ``tol`` / 4), within a still run, after 50 ms in which every station was steady; if 10
        windows later every station is steady again, the others at their angles from before and the
        jumped ones still moved, that station moved while the device stayed put (``station_jumps``;
        the survey keeps only the stops before it)."""
        hist = d.jump_history
        hist.append((int(w.timecode), ka))
        while len(hist) > 2 and hist[1][0] <= w.timecode - 2 * JUMP_SPAN_TICKS:
            hist.popleft()

        def per_station(a: dict, b: dict) -> dict[int, float]:
            diff: dict[int, list[float]] = {}
            for k, v in a.items():
                if k in b:
                    diff.setdefault(k[0], []).append(abs(v - b[k]))
            return {st: float(statistics.median(v)) for st, v in diff.items() if len(v) >= 3}

        if d.jump_candidate is not None:
            t_jump, ref, n = d.jump_candidate
            d.jump_candidate = (t_jump, ref, n + 1)
            if n + 1 >= 10:
                d.jump_candidate = None
                med = per_station(ka, ref)
                steady = per_station(ka, _at(hist, w.timecode - JUMP_SPAN_TICKS))  # steady again after it
                moved = sorted(st for st, v in med.items() if v > 3 * tol)
                if moved and any(v <= tol for v in med.values()) and steady and max(steady.values()) <= tol / 4:
                    d.station_jumps.append((t_jump, moved))
            return
        if w.timecode - hist[0][0] < 3 * JUMP_SPAN_TICKS // 2 or len(d.run) < 10:
            return
        old = _at(hist, w.timecode - JUMP_SPAN_TICKS)
        # (no station's median change can pass 3 tol unless some angle's change does: the usual
        # still window stops here, at a third of what the per-station medians cost)
        if max((abs(v - old[k]) for k, v in ka.items() if k in old), default=0.0) <= 3 * tol:
            return
        med = per_station(ka, old)
        if len(med) >= 2 and max(med.values()) > 3 * tol and min(med.values()) <= tol / 4:
            before = per_station(old, hist[0][1])  # a step from rest, not the end of a move
            if before and max(before.values()) <= tol / 4:
                d.jump_candidate = (int(w.timecode), old, 0)

    @staticmethod
    def _imu_between(d: _DeviceState, t0: int, t1: int) -> tuple[np.ndarray, np.ndarray]:
        """The buffered IMU samples in [t0, t1] (ticks): times (N,) and accelerometer (N, 3), g."""
        parts = [(t[m], a[m]) for t, a in d.imu if len(t) and t[0] <= t1 and t[-1] >= t0
                 for m in [(t >= t0) & (t <= t1)]]
        if not parts:
            return np.zeros(0, np.int64), np.zeros((0, 3))
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def _accel_between(self, d: _DeviceState, t0: int, t1: int) -> np.ndarray | None:
        a = self._imu_between(d, t0, t1)[1]
        return np.mean(a, axis=0) if len(a) else None

    def _samples(self, d: _DeviceState, windows: list[SolveWindow], static: bool = False) -> list[GeometrySample]:
        """At most ``max_samples`` windows, evenly spread.  ``static`` (one merged device pose): each
        hit once - windows share sweeps (LH1: a sweep is in about two of the windows), and a hit
        counted twice adds no information but halves the station covariance the solve reports."""
        if len(windows) > self.options.max_samples:
            idx = np.linspace(0, len(windows) - 1, self.options.max_samples).round().astype(int)
            windows = [windows[i] for i in idx]
        out = []
        seen: set[tuple[int, int, int, int]] = set()
        for w in windows:
            t0 = int(w.hit_timecode.min()) if len(w.hit_timecode) else w.timecode
            m = w.meas
            if static:
                keys = list(zip(m.station.tolist(), m.axis.tolist(), m.sensor.tolist(), w.hit_timecode.tolist()))
                if out:
                    m = m.select(np.array([k not in seen for k in keys], bool))
                seen.update(keys)
            out.append(GeometrySample(m, self._accel_between(d, t0, w.timecode)))
        return out

    def _coverage(self, windows: list[SolveWindow]) -> dict[int, int]:
        """lighthouse -> windows in which it saw >= min_sensors sensors on both axes."""
        cov: dict[int, int] = {}
        for w in windows:
            for k in w.meas.stations():
                if len(w.meas.axis_pairs(k)[0]) >= self.options.min_sensors:
                    cov[k] = cov.get(k, 0) + 1
        return cov

    def feed(self, w: SolveWindow) -> bool:
        """One window of a device (before or after the geometry is known); returns True when the
        geometry has just become ready (the caller then replays its held-back windows)."""
        d = self.devices.get(w.device)
        if d is None:
            return False
        if d.first_tc is None:
            d.first_tc = w.timecode
        if not self.ready or self.keep_runs:  # still runs serve the bootstrap (and the survey) only
            self._static_update(d, w)
        d.recent.append(w)
        if self.ready:
            self._late_stations(d)
            return False
        return self._try_bootstrap(d, w, final=False)

    def finish(self) -> bool:
        """End of the stream: solve from whatever was seen if the geometry is still unknown."""
        if self.ready:
            return False
        for d in sorted(self.devices.values(), key=lambda d: -len(d.recent)):
            if d.recent and self._try_bootstrap(d, d.recent[-1], final=True):
                return True
        return False

    # ------------------------------------------------------------------ solving
    def _models_for_geometry(self) -> dict[int, StationModel]:
        return {k: StationModel(e.generation, e.calibration, None) for k, e in self.registry.entries.items()
                if e.calibration is not None}

    def _try_bootstrap(self, d: _DeviceState, w: SolveWindow, final: bool) -> bool:
        o = self.options
        cal = set(self.registry.calibrated())
        if not cal:
            return False
        waited = (w.timecode - (d.first_tc or w.timecode)) / TICKS_PER_SECOND
        static_ok = len(d.run) >= o.min_static_windows
        if static_ok:
            cov = self._coverage(d.run)
            seen = {k for k, n in cov.items() if n >= o.min_static_windows // 3}
            if not (seen & cal):
                static_ok = False
            elif (seen - cal) and waited < o.max_wait_s and not final:
                return False  # a station of the run still lacks its calibration: wait for its OOTX
        if self.source in ("file", "companion"):
            if not self.registry.posed():
                if final or waited >= o.max_wait_s:
                    self._note(f"no station pose from the {self.source}: solving from the capture")
                    self.source = "solve"
                else:
                    return False
            else:
                if static_ok or final or waited >= o.max_wait_s:
                    windows = d.run if static_ok else list(d.recent)
                    if self._check_moved(d, windows, static_ok):
                        self._mark_ready(d.model.name)
                        return True
                    # the loaded poses disagree and none can be trusted: solved from the capture below
                else:
                    return False
        if static_ok:
            windows, static = d.run, True
        elif (final or waited >= o.max_wait_s) and max(len(d.run), len(d.best_run)) >= 30:
            windows, static = max(d.run, d.best_run, key=len), True
        elif final or waited >= o.max_wait_s:
            windows, static = list(d.recent), False
        else:
            return False
        sol = solve_station_geometry(self._samples(d, windows, static), d.model.points, self._models_for_geometry(),
                                     world=o.world, sigma_rad=o.sigma_rad, gravity_sigma_rad=o.gravity_sigma_rad,
                                     normals_device=d.model.normals, static=static)
        if not sol.T_world_station:
            self._note(f"geometry from {d.model.name} failed: {sol.status.value} {sol.message}")
            if final or not static:
                return False
            d.run, d.ref = [], {}
            return False
        for k, T in sol.T_world_station.items():
            self.registry.set_pose(k, T, "solved" + ("" if static else " (moving device)"))
        self.solution = sol
        self.reference_timecode = windows[0].timecode
        self._align()
        self._mark_ready(d.model.name)
        return True

    def _mark_ready(self, device: str) -> None:
        self.ready = True
        self.solved_from = device

    def _align(self) -> None:
        if self.options.align != "libsurvive":
            return
        theirs = self.registry.companion_poses()
        ours = {k: e.T_world_station for k, e in self.registry.entries.items() if e.T_world_station is not None}
        T = alignment_to(ours, theirs)
        if T is None:
            self._note("align=libsurvive: no station in common with the .json; world left as solved")
            return
        for k, Tk in ours.items():
            self.registry.set_pose(k, T @ Tk, self.registry.entries[k].pose_source + ", aligned to libsurvive")

    def _check_moved(self, d: _DeviceState, windows: list[SolveWindow], static: bool) -> bool:
        """Check the loaded poses against ``windows`` (``station_setup.apply_stale_check``); False when
        they disagree and none can be trusted (the poses are then cleared and solved from the capture)."""
        if not self.options.check_moved:
            return True
        posed = {k: self.registry.models[k] for k in self.registry.posed()}
        if len(posed) < 2:
            return True
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", StationMovedWarning)
            poses, checks = check_and_resolve_moved_stations(
                self._samples(d, windows, static), d.model.points, posed, sigma_rad=self.options.sigma_rad,
                normals_device=d.model.normals, static=static)
        for c in caught:
            self._note(str(c.message))
            warnings.warn(StationMovedWarning(str(c.message)), stacklevel=3)
        ok = apply_stale_check(self.registry, posed, poses, checks, int(windows[-1].timecode) if windows else 0,
                               self.events)
        if not ok:
            self.source = "solve"
        return ok

    def _late_stations(self, d: _DeviceState) -> None:
        o = self.options
        posed = set(self.registry.posed())
        todo = [k for k in self.registry.calibrated() if k not in posed]
        if not todo or not posed:
            return
        recent = list(d.recent)[-4 * o.min_late_windows:]
        cov = self._coverage(recent)
        todo = [k for k in todo if cov.get(k, 0) >= o.min_late_windows]
        if not todo:
            return
        # do not retry a failed station on every window
        todo = [k for k in todo if self._retry_due(k)]
        if not todo:
            return
        static = len(d.run) >= o.min_late_windows
        windows = d.run[-o.max_samples:] if static else recent
        windows = [w for w in windows if set(w.meas.stations()) & posed]
        fixed = {k: self.registry.entries[k].T_world_station for k in posed}
        models = {k: StationModel(self.registry.entries[k].generation, self.registry.entries[k].calibration, None)
                  for k in set(todo) | posed}
        sol = solve_station_geometry(self._samples(d, windows, static), d.model.points, models, sigma_rad=o.sigma_rad,
                                     gravity_sigma_rad=o.gravity_sigma_rad, normals_device=d.model.normals,
                                     static=static, fixed_stations=fixed)
        for k in todo:
            T = sol.T_world_station.get(k)
            if T is not None and k not in fixed:
                self.registry.set_pose(k, T, "solved later, others fixed")
                self._note(f"lighthouse {k}: solved later from {d.model.name} "
                                     f"(residual {sol.residual_rms_rad.get(k, float('nan')):.2e} rad)")
            else:
                self._late_failed[k] = self._late_failed.get(k, 0) + 1
                self._note(f"lighthouse {k}: could not be solved yet ({sol.status.value} {sol.message})")

    def _retry_due(self, k: int) -> bool:
        """A station that failed to solve is retried after a growing number of windows."""
        n = self._late_failed.get(k, 0)
        if n == 0:
            return True
        c = self._late_wait.get(k, 0) + 1
        self._late_wait[k] = c
        if c >= self.options.min_late_windows * min(2 ** n, 32):
            self._late_wait[k] = 0
            return True
        return False

