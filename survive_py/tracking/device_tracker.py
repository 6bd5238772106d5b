"""Per-device pose tracking over solve windows: warm start, motion compensation, loss recovery.

:class:`DeviceTracker` is the one per-window tracker of the project (the solver package has none: it
must not import ``survive_py``).  It wraps :func:`solver.pose_solver.solve_pose`: warm start from the
last good pose; one retry from a fresh PnP initialisation when a warm-started solve fails; the warm
start is dropped after ``max_failures`` failed windows.  On top of that it has a **constant-velocity
motion model** (``motion_compensation``) and **static averaging** (``static_averaging``, below); with
both off it is plain warm-started per-window solving.  The motion model:

* The body-frame twist ``[omega (rad/s), v (m/s)]`` is fitted by linear regression to the good poses
  of the last ``history_s`` seconds (world-frame rotation vectors and positions against time,
  rotated into the newest pose's body axes).  It is used only if it is significant: some component
  more than ``3`` standard errors from zero, and faster than 1 cm/s or 0.02 rad/s (slower motion
  moves a sensor less than 0.4 mm within an LH1 cycle); else the device is taken as still.
* The warm start is the last good pose moved by the twist to the window's reference time.
* A window's angles are hit at different times (LH1: four sweeps over 25 ms).  With a twist, the
  sensors of each (station, axis) sweep are placed where the device carried them at that sweep's
  mean time ``dt <= 0`` before the reference: ``p' = Exp(omega dt) p + v dt`` in the reference
  device frame, so the solve returns the pose at the window's reference time (its newest hit).

**Static averaging.**  While the device is still - for every (station, axis), the median absolute
change of its re-observed angles against the first window of the current still run stays below
``static_tol_rad`` (0.5 mrad, ~1.5 mm at 3 m; see :meth:`DeviceTracker._still_update`) - the pose is solved from the angles of the latest run windows (up to ``static_windows`` = 30
windows, each hit once though windows share sweeps) as one pose: the error then falls as 1/sqrt(windows) instead of staying at the per-sweep
bound.  The first window that moves ends the run (and its solve is a per-window one again).

Poses are ``T_world_device`` of the configuration's ``modelPoints`` frame; times in 48 MHz ticks.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from solver.measurements import AngleMeasurements, StationModel
from solver.pose_solver import PoseSolution, PoseSolverOptions, PoseStatus, solve_pose
from solver.se3 import Transform, so3_exp, so3_exp_batch, so3_log
from survive_py.tracking.sweep_grouping import TICKS_PER_SECOND, SolveWindow

_NO_RETRY = (PoseStatus.TOO_FEW_MEASUREMENTS, PoseStatus.NO_USABLE_STATION, PoseStatus.INVALID_INPUT)


def fit_twist(history: list[tuple[int, Transform]], min_poses: int = 4, min_span_s: float = 0.02,
              significance: float = 3.0, min_speed_m_s: float = 0.01, min_rate_rad_s: float = 0.02
              ) -> np.ndarray | None:
    """Body-frame twist ``[omega, v]`` (rad/s, m/s) at the newest pose of ``history`` ((timecode,
    T_world_device) pairs, oldest first), or None if there are too few poses or no significant
    motion (see the module docstring)."""
    if len(history) < min_poses:
        return None
    t = np.array([tc for tc, _ in history], float) / TICKS_PER_SECOND
    if t[-1] - t[0] < min_span_s:
        return None
    T_last = history[-1][1]
    rot = np.array([so3_log(T.R @ T_last.R.T) for _, T in history])  # world-frame rotation vectors
    pos = np.array([T.t for _, T in history])
    y = np.hstack([rot, pos])
    tc = t - t.mean()
    var = float(tc @ tc)
    slope = (tc @ (y - y.mean(axis=0))) / var
    resid = y - y.mean(axis=0) - np.outer(tc, slope)
    dof = max(len(t) - 2, 1)
    se = np.sqrt(np.sum(resid ** 2, axis=0) / dof / var)
    if not np.any(np.abs(slope) > significance * np.maximum(se, 1e-12)):
        return None
    if np.linalg.norm(slope[3:]) < min_speed_m_s and np.linalg.norm(slope[:3]) < min_rate_rad_s:
        return None  # slower than this moves a sensor < 0.4 mm within one LH1 cycle: still
    R = T_last.R
    return np.concatenate([R.T @ slope[:3], R.T @ slope[3:]])


def move(T: Transform, twist_body: np.ndarray, dt_s: float) -> Transform:
    """``T @ (Exp(omega dt), v dt)``: the pose ``dt_s`` later under a constant body twist."""
    return T @ Transform(so3_exp(twist_body[:3] * dt_s), twist_body[3:] * dt_s)


class DeviceTracker:
    """Tracks one device (see the module docstring).

    :param points: (S, 3) ``modelPoints`` (m).  :param normals: (S, 3) or None.
    :param stations: live mapping lighthouse -> StationModel (read at every solve).
    """

    def __init__(self, points: npt.ArrayLike, normals: npt.ArrayLike | None, stations: Mapping[int, StationModel],
                 options: PoseSolverOptions = PoseSolverOptions(), motion_compensation: bool = True,
                 history_s: float = 0.1, max_failures: int = 3, static_averaging: bool = True,
                 static_windows: int = 30, static_tol_rad: float = 5e-4) -> None:
        self.P = np.asarray(points, float)
        self.N = None if normals is None else np.asarray(normals, float)
        self.stations = stations
        self.options = options
        self.motion_compensation = motion_compensation
        self.history_ticks = int(history_s * TICKS_PER_SECOND)
        self.max_failures = max_failures
        self.history: deque[tuple[int, Transform]] = deque(maxlen=64)
        self.failures = 0
        self.twist: np.ndarray | None = None
        self.compensated = 0
        self.static_averaging = static_averaging
        self.static_windows = static_windows
        self.static_tol_rad = static_tol_rad
        self.still: deque[SolveWindow] = deque(maxlen=static_windows)
        self._still_ref: dict[tuple[int, int, int], tuple[float, int]] = {}
        self._still_checked: set[tuple[int, int]] = set()
        self.averaged = 0

    @property
    def last_good(self) -> Transform | None:
        return self.history[-1][1] if self.history else None

    def reset(self) -> None:
        self.history.clear()
        self.failures = 0
        self.twist = None

    def _prediction(self, tc: int) -> Transform | None:
        if not self.history:
            return None
        t0, T0 = self.history[-1]
        if self.twist is None:
            return T0
        return move(T0, self.twist, (tc - t0) / TICKS_PER_SECOND)

    def _compensated(self, w: SolveWindow, T_init: Transform) -> PoseSolution:
        """Solve with each sweep's sensors moved to where the twist carried them (virtual sensors
        ``sweep * S + sensor``); ``sensors_used`` is recounted on the real sensor ids."""
        S = len(self.P)
        g = w.sweep_index()
        G = int(g.max()) + 1 if g.size else 0
        dt = w.dt_s()
        dt_g = np.array([dt[g == i].mean() for i in range(G)])
        tw = self.twist
        assert tw is not None
        Rg = so3_exp_batch(np.outer(dt_g, tw[:3]))  # (G, 3, 3)
        Pv = (np.einsum("gij,sj->gsi", Rg, self.P) + (dt_g[:, None] * tw[None, 3:])[:, None, :]).reshape(-1, 3)
        Nv = None if self.N is None else np.einsum("gij,sj->gsi", Rg, self.N).reshape(-1, 3)
        m = w.meas
        sensor_ok = (m.sensor >= 0) & (m.sensor < S)
        vs = np.where(sensor_ok, g * S + m.sensor, -1)
        mv = AngleMeasurements(m.station, vs, m.axis, m.angle)
        sol = solve_pose(mv, Pv, self.stations, T_init, self.options, Nv)
        if sol.inlier_mask is not None:
            used = m.select(sol.inlier_mask)
            sol = replace(sol, sensors_used={k: int(np.unique(used.sensor[used.station == k]).size)
                                             for k in used.stations()})
        return sol

    def _still_update(self, w: SolveWindow) -> bool:
        """Extend or restart the still run with ``w``; True if ``w`` continues an established still run.

        Only angles of *other* sweeps than the run's reference ones are compared (hits with another
        timecode): consecutive windows share most of their sweeps (LH1: three of four), and those
        identical angles must not make a moving device look still.  Each ``(station, axis)`` is
        judged on its own (the median change of its sensors): a move along one sweep's direction
        hardly changes the other axis' angles.  The run is *established* (its windows are averaged)
        once every ``(station, axis)`` of the window has been compared at least once."""
        m = w.meas
        ok = np.isfinite(m.angle)
        ka = {(int(a), int(b), int(c)): (float(v), int(t)) for a, b, c, v, t in
              zip(m.station[ok], m.axis[ok], m.sensor[ok], m.angle[ok], w.hit_timecode[ok])}
        diffs: dict[tuple[int, int], list[float]] = {}
        for k, (v, t) in ka.items():
            r = self._still_ref.get(k)
            if r is not None and t != r[1]:
                diffs.setdefault(k[:2], []).append(abs(v - r[0]))
        moved = any(np.median(d) > self.static_tol_rad for d in diffs.values() if len(d) >= 2)
        if self.still and diffs and not moved:
            self.still.append(w)
            for k, v in ka.items():
                self._still_ref.setdefault(k, v)
            self._still_checked.update(k for k, d in diffs.items() if len(d) >= 2)
            return {k[:2] for k in ka} <= self._still_checked
        self.still.clear()
        self.still.append(w)
        self._still_ref = ka
        self._still_checked = set()
        return False

    def _still_measurements(self) -> list[AngleMeasurements]:
        """The still run's angles, oldest window first, each hit once: windows share sweeps (LH1:
        a sweep is in up to four windows), so a hit already in a later window is left out of the
        earlier ones.  The newest window comes last and whole."""
        seen: set[tuple[int, int, int, int]] = set()
        out: list[AngleMeasurements] = []
        for x in reversed(self.still):
            m = x.meas
            keys = list(zip(m.station.tolist(), m.axis.tolist(), m.sensor.tolist(), x.hit_timecode.tolist()))
            if out:
                m = m.select(np.array([k not in seen for k in keys], bool))
            seen.update(keys)
            out.append(m)
        return out[::-1]

    def update(self, w: SolveWindow) -> PoseSolution:
        still = self._still_update(w) if self.static_averaging else False
        T_pred = self._prediction(w.timecode)
        if still and T_pred is not None and len(self.still) > 1:
            meas = AngleMeasurements.concatenate(self._still_measurements())
            sol = solve_pose(meas, self.P, self.stations, self.history[-1][1], self.options, self.N)
            if sol.ok and sol.T_world_device is not None:
                self.averaged += 1
                n = len(w.meas)  # report this window's inliers and counts, the pose is the run's
                mask = None if sol.inlier_mask is None else sol.inlier_mask[-n:]
                used = w.meas.select(mask) if mask is not None else w.meas
                sol = replace(sol, inlier_mask=mask,
                              sensors_used={k: int(np.unique(used.sensor[used.station == k]).size)
                                            for k in used.stations()},
                              message=f"still: {len(self.still)} windows")
                self.history.append((w.timecode, sol.T_world_device))
                while self.history and w.timecode - self.history[0][0] > self.history_ticks:
                    self.history.popleft()
                self.failures = 0
                self.twist = None
                return sol
        T_pred = self._prediction(w.timecode)
        if T_pred is not None and self.motion_compensation and self.twist is not None and len(w.meas):
            sol = self._compensated(w, T_pred)
            if sol.ok:
                self.compensated += 1
        else:
            sol = solve_pose(w.meas, self.P, self.stations, T_pred, self.options, self.N)
        if not sol.ok and T_pred is not None and sol.status not in _NO_RETRY:
            retry = solve_pose(w.meas, self.P, self.stations, None, self.options, self.N)
            if retry.ok:
                sol = retry
                self.history.clear()  # a jump: the old motion no longer applies
                self.twist = None
        if sol.ok and sol.T_world_device is not None:
            self.history.append((w.timecode, sol.T_world_device))
            while self.history and w.timecode - self.history[0][0] > self.history_ticks:
                self.history.popleft()
            self.failures = 0
            self.twist = fit_twist(list(self.history)) if self.motion_compensation else None
        else:
            self.failures += 1
            if self.failures >= self.max_failures:
                self.reset()
        return sol
