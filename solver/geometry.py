"""Base-station geometry: every station's ``T_world_station`` from a stationary or slowly moving device.

Input: a list of :class:`GeometrySample` (the angles of one or a few sweeps at one device pose, and
optionally the accelerometer at rest), the device's sensor model, and each station's generation and
calibration.  Output: :class:`GeometrySolution` with the station poses, their covariances, device
poses per sample and residual statistics per station.

World frame (:class:`WorldFrameSpec`), metres, **z up** (opposite to gravity, from the accelerometer):

* ``origin="device_start"`` (default): origin at the device frame's origin in sample 0; +x is the
  horizontal projection of the device's +x axis in sample 0 (its +y axis if +x is within 10 deg of
  vertical), +z up, +y = z cross x.
* ``origin="first_station"``: origin at the centre of ``reference_station`` (default: the smallest
  station key solved); +x is the horizontal projection of that station's viewing direction (its
  -Z axis), +z up.
* ``height_offset_m`` is then added to every z (e.g. the height of the device above the floor).

Without any accelerometer data the world's z is the device's z in sample 0 (status ``NO_GRAVITY``).

Method
    1. Initialise: sample 0's device pose from gravity and the heading rule; each station by PnP
       (:mod:`solver.pnp_init`) from a sample with a known device pose; other samples by
       :func:`solver.pose_solver.solve_pose`; repeated until nothing new connects.
    2. Bundle adjustment by Levenberg-Marquardt on the normal equations of the analytic **sparse**
       Jacobian (scipy.sparse; ``scipy.optimize.least_squares`` was tried: its exact trust-region
       solver takes an SVD of the full Jacobian, ~1.4 s per step here, and its LSMR variant stalled on
       the stiff gauge priors): unknowns = 6 per station + 6 per sample (rotation as a right increment
       ``R0 Exp(omega)``, translation as a world increment); residuals = whitened angle residuals
       under a Huber loss (threshold ``huber_k`` sigmas, applied as a square-root-Huber transform),
       gravity residuals ``R_world_device^T e_z - a/|a|`` with ``gravity_sigma_rad`` and, for the
       gauge, sample 0's position and heading held by stiff priors.  ``static=True`` merges all
       samples into one device pose.
    3. Gross outliers (> ``outlier_sigmas``) are dropped and the adjustment is repeated once.

:func:`check_and_resolve_moved_stations` compares a saved geometry with new samples and re-solves,
with a :class:`StationMovedWarning`, the stations that moved.
"""

from __future__ import annotations

import enum
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.linalg import cho_factor, cho_solve

from solver.measurements import AngleMeasurements, StationModel
from solver.pnp_init import initialise_from_station
from solver.pose_refine import wrap_angle
from solver.pose_solver import PoseSolverOptions, solve_pose
from solver.reprojection import model_for, predict
from solver.se3 import (Transform, skew, so3_exp, so3_exp_batch, so3_right_jacobian,
                        so3_right_jacobian_batch)

ArrayF = npt.NDArray[np.float64]

_PRIOR_SIGMA = 1e-7  # stiffness of the gauge priors (m / rad)


class StationMovedWarning(UserWarning):
    """A base station no longer fits its saved pose and was re-solved."""


class GeometryStatus(enum.Enum):
    OK = "ok"
    NO_GRAVITY = "no_gravity"  # solved, but world z = device z of sample 0 (no accelerometer data)
    PARTIAL = "partial"  # some stations could not be solved (see ``unsolved``)
    HIGH_RESIDUAL = "high_residual"
    NOT_CONVERGED = "not_converged"
    TOO_FEW_MEASUREMENTS = "too_few_measurements"
    INVALID_INPUT = "invalid_input"

    @property
    def ok(self) -> bool:
        return self in (GeometryStatus.OK, GeometryStatus.NO_GRAVITY)


@dataclass(frozen=True)
class WorldFrameSpec:
    origin: Literal["device_start", "first_station"] = "device_start"
    reference_station: int | None = None
    height_offset_m: float = 0.0


@dataclass(frozen=True)
class GeometrySample:
    """Angles seen at one device pose; ``accel_device`` = mean accelerometer at rest (device frame,
    any unit, only the direction is used: it points **up**), or None."""

    meas: AngleMeasurements
    accel_device: ArrayF | None = None


@dataclass(frozen=True)
class GeometrySolution:
    status: GeometryStatus
    T_world_station: dict[int, Transform] = field(default_factory=dict)
    station_covariance: dict[int, ArrayF] = field(default_factory=dict)  # 6x6 tangent [omega, v], right pert.
    T_world_device: list[Transform | None] = field(default_factory=list)  # per input sample (static: one)
    residual_rms_rad: dict[int, float] = field(default_factory=dict)
    measurements_used: dict[int, int] = field(default_factory=dict)
    unsolved: dict[int, str] = field(default_factory=dict)
    world: WorldFrameSpec = WorldFrameSpec()
    gravity_used: bool = False
    outliers: int = 0
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status.ok


def _up_from_accel(a: npt.ArrayLike | None) -> ArrayF | None:
    if a is None:
        return None
    v = np.asarray(a, float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-6:
        return None
    return v / np.linalg.norm(v)


def _heading_axis(up_d: ArrayF) -> ArrayF:
    ex = np.array([1.0, 0.0, 0.0])
    return ex if abs(ex @ up_d) < np.cos(np.radians(10)) else np.array([0.0, 1.0, 0.0])


def _level_rotation(up_d: ArrayF) -> ArrayF:
    """R_world_device (rows = world axes in device coordinates) with world z = up_d and the heading
    axis of the device projected onto +x."""
    h = _heading_axis(up_d)
    x = h - (h @ up_d) * up_d
    x /= np.linalg.norm(x)
    y = np.cross(up_d, x)
    return np.stack([x, y, up_d])  # rows: world axes in device coordinates


def _clean(meas: AngleMeasurements, n_sensors: int, usable: set[int]) -> AngleMeasurements:
    keep = meas.well_formed_mask(n_sensors) & np.isin(meas.station, list(usable))
    return meas.select(keep)


def solve_station_geometry(
    samples: Sequence[GeometrySample],
    points_device: npt.ArrayLike,
    stations: Mapping[int, StationModel],
    world: WorldFrameSpec = WorldFrameSpec(),
    sigma_rad: float = 1e-4,
    gravity_sigma_rad: float = 1e-3,
    normals_device: npt.ArrayLike | None = None,
    static: bool = False,
    fixed_stations: Mapping[int, Transform] | None = None,
    huber_k: float = 3.0,
    outlier_sigmas: float = 6.0,
    max_iterations: int = 50,
) -> GeometrySolution:
    """Solve every station's pose in the world frame (see the module docstring).

    :param stations: key -> StationModel; only ``generation`` and ``calibration`` are used (poses
        are solved), except for keys in ``fixed_stations``.
    :param gravity_sigma_rad: direction noise (rad) of one sample's accelerometer mean; with
        ``static=True`` the mean over all samples is used with ``gravity_sigma_rad / sqrt(n)``.  An
        accelerometer *bias* is not modelled: it tilts the world (apply the IMU calibration first).
    :param fixed_stations: stations whose ``T_world_station`` is known and held fixed; then they
        define the world (no gauge priors, ``world`` is ignored) - used to re-solve moved stations.
    :return: a :class:`GeometrySolution`; bad data gives a status, never an exception.
    """
    try:
        return _solve(samples, points_device, stations, world, sigma_rad, gravity_sigma_rad, normals_device,
                      static, dict(fixed_stations or {}), huber_k, outlier_sigmas, max_iterations)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return GeometrySolution(GeometryStatus.INVALID_INPUT, message=f"{type(exc).__name__}: {exc}")


def _solve(samples, points_device, stations, world, sigma, g_sigma, normals, static, fixed, huber_k,
           outlier_sigmas, max_iterations) -> GeometrySolution:
    P = np.asarray(points_device, float)
    if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
        return GeometrySolution(GeometryStatus.INVALID_INPUT, message="points_device must be finite (S, 3)")
    unsolved: dict[int, str] = {}
    usable: set[int] = set()
    for k, st in stations.items():
        if st.calibration is None:
            unsolved[k] = "no calibration yet"
        elif st.generation not in (1, 2):
            unsolved[k] = f"bad generation {st.generation}"
        else:
            usable.add(k)
    usable |= set(fixed)
    if not samples:
        return GeometrySolution(GeometryStatus.TOO_FEW_MEASUREMENTS, unsolved=unsolved, message="no samples")
    metas = [_clean(s.meas, len(P), usable) for s in samples]
    ups = [_up_from_accel(s.accel_device) for s in samples]
    g_sigmas = [g_sigma] * len(samples)
    if static:
        metas = [AngleMeasurements.concatenate(metas)]
        good = [u for u in ups if u is not None]
        ups = [(_up_from_accel(np.mean(good, axis=0)) if good else None)]
        g_sigmas = [g_sigma / np.sqrt(max(len(good), 1))]  # the mean of n independent readings
    n_s = len(metas)
    seen = set().union(*[set(m.stations()) for m in metas])
    for k in sorted(usable - seen - set(fixed)):
        unsolved[k] = "never seen"
    free = sorted((usable & seen) - set(fixed))
    models = {k: stations[k] if k in stations else StationModel(1) for k in usable}
    if not free and not fixed:
        return GeometrySolution(GeometryStatus.TOO_FEW_MEASUREMENTS, unsolved=unsolved,
                                message="no calibrated station was seen")

    # ---------- initialisation ----------
    T_dev: list[Transform | None] = [None] * n_s
    T_st: dict[int, Transform] = dict(fixed)
    gauge = not fixed
    gravity_used = any(u is not None for u in ups)
    if gauge:
        u0 = ups[0]
        T_dev[0] = Transform(_level_rotation(u0) if u0 is not None else np.eye(3), np.zeros(3))
    opts = PoseSolverOptions(sigma_rad=sigma, min_measurements=8)
    progress = True
    while progress:
        progress = False
        for k in free:
            if k in T_st:
                continue
            for i in range(n_s):
                Td = T_dev[i]
                if Td is None or k not in metas[i].stations():
                    continue
                init = initialise_from_station(P, metas[i], k, models[k], normals, sigma_rad=sigma)
                if init.ok and init.T_station_device is not None:
                    T_st[k] = Td @ init.T_station_device.inverse()
                    progress = True
                    break
        for i in range(n_s):
            if T_dev[i] is not None:
                continue
            known = {k: StationModel(models[k].generation, models[k].calibration, T_st[k])
                     for k in T_st if k in metas[i].stations()}
            if not known:
                continue
            mi = metas[i].select(np.isin(metas[i].station, list(known)))
            # warm start from the nearest solved sample (slowly moving device), else PnP
            solved = [j for j in range(n_s) if T_dev[j] is not None]
            sol = None
            if solved:
                near = min(solved, key=lambda j: abs(j - i))
                sol = solve_pose(mi, P, known, T_dev[near], opts, normals)
            if sol is None or not sol.ok:
                sol = solve_pose(mi, P, known, None, opts, normals)
            if sol.ok and sol.T_world_device is not None:
                T_dev[i] = sol.T_world_device
                progress = True
    for k in free:
        if k not in T_st:
            unsolved[k] = "could not be initialised (too few sensors seen together with a solved frame)"
    free = [k for k in free if k in T_st]
    active = [i for i in range(n_s) if T_dev[i] is not None]
    if not free and not fixed:
        return GeometrySolution(GeometryStatus.TOO_FEW_MEASUREMENTS, unsolved=unsolved,
                                message="no station could be initialised")
    if gauge and 0 not in active:
        return GeometrySolution(GeometryStatus.INVALID_INPUT, message="sample 0 could not be used")

    # ---------- bundle adjustment ----------
    stations_all = {k: StationModel(models[k].generation, models[k].calibration, T_st[k]) for k in T_st}
    meas_rows = []
    for i in active:
        m = metas[i].select(np.isin(metas[i].station, list(stations_all)))
        meas_rows.append((i, m))
    inlier = {i: np.ones(len(m), bool) for i, m in meas_rows}
    n_out = 0
    converged, n_iter, final_cost = False, 0, float("nan")
    for _round in range(2):
        problem = _BA(P, stations_all, free, active, [(i, m.select(inlier[i])) for i, m in meas_rows],
                      {i: ups[i] for i in active}, T_dev, sigma, {i: g_sigmas[i] for i in active}, huber_k, gauge,
                      gravity_used)
        if problem.n_angle_rows < 6:
            return GeometrySolution(GeometryStatus.TOO_FEW_MEASUREMENTS, unsolved=unsolved,
                                    message="too few measurements for the adjustment")
        x_sol, converged, n_iter, final_cost = problem.solve(max_iterations)

        # update estimates
        for k in free:
            stations_all[k] = StationModel(models[k].generation, models[k].calibration, problem.station_pose(k))
        for i in active:
            T_dev[i] = problem.device_pose(i)
        # outlier rejection on raw angle residuals
        changed = False
        for i, m in meas_rows:
            r = _angle_residuals(P, T_dev[i], m, stations_all)
            new = np.abs(r) <= outlier_sigmas * sigma
            if not np.array_equal(new, inlier[i]) and np.sum(new) >= 6:
                inlier[i] = new
                changed = True
        n_out = int(sum(np.sum(~v) for v in inlier.values()))
        if not changed:
            break

    # ---------- covariance of the station poses ----------
    cov: dict[int, ArrayF] = {}
    try:
        J = problem.jacobian(x_sol)
        H = (J.T @ J).toarray()
        C = np.linalg.inv(H)
        for k in free:
            o = problem.station_offset[k]
            cov[k] = _to_body_tangent(C[o:o + 6, o:o + 6], stations_all[k].T_world_station.R)
    except np.linalg.LinAlgError:
        pass

    # ---------- statistics ----------
    rms: dict[int, float] = {}
    used: dict[int, int] = {}
    sq: dict[int, list[ArrayF]] = {}
    for i, m in meas_rows:
        mm = m.select(inlier[i])
        r = _angle_residuals(P, T_dev[i], mm, stations_all)
        for k in mm.stations():
            sq.setdefault(k, []).append(r[mm.station == k])
    for k, parts in sq.items():
        allr = np.concatenate(parts)
        rms[k] = float(np.sqrt(np.mean(allr ** 2)))
        used[k] = int(allr.size)

    # ---------- world frame ----------
    T_fix = Transform.identity()
    if gauge and world.origin == "first_station":
        ref = world.reference_station if world.reference_station is not None else min(free)
        if ref not in stations_all:
            return GeometrySolution(GeometryStatus.INVALID_INPUT, unsolved=unsolved,
                                    message=f"reference station {ref} was not solved")
        Tr = stations_all[ref].T_world_station
        d = Tr.R @ np.array([0.0, 0.0, -1.0])
        psi = float(np.arctan2(d[1], d[0]))
        Rz = so3_exp([0.0, 0.0, -psi])
        T_fix = Transform(Rz, -Rz @ Tr.t)
    if gauge:
        T_fix = Transform(np.eye(3), np.array([0.0, 0.0, world.height_offset_m])) @ T_fix
    out_st = {k: T_fix @ stations_all[k].T_world_station for k in free}
    if not gauge:
        out_st.update({k: fixed[k] for k in fixed})
    dev_out = [None if T is None else T_fix @ T for T in T_dev]

    if not converged:
        status = GeometryStatus.NOT_CONVERGED
    elif any(v > 5 * sigma for k, v in rms.items() if k in free):
        status = GeometryStatus.HIGH_RESIDUAL
    elif any(k in unsolved for k in usable) or any(k in unsolved for k in stations):
        status = GeometryStatus.PARTIAL
    elif gauge and not gravity_used:
        status = GeometryStatus.NO_GRAVITY
    else:
        status = GeometryStatus.OK
    return GeometrySolution(status, out_st, cov, dev_out, rms, used, unsolved, world, gravity_used, n_out,
                            message=f"LM: {n_iter} iterations, cost {final_cost:.1f}")


def _to_body_tangent(C_param: ArrayF, R: ArrayF) -> ArrayF:
    """Covariance of [omega, tau_world] -> covariance of the right-perturbation tangent [omega, v_body]."""
    A = np.zeros((6, 6))
    A[:3, :3] = np.eye(3)
    A[3:, 3:] = R.T
    return A @ C_param @ A.T


def _angle_residuals(P: ArrayF, T_wd: Transform, meas: AngleMeasurements,
                     stations: Mapping[int, StationModel]) -> ArrayF:
    r = np.empty(len(meas))
    for k in meas.stations():
        idx = np.flatnonzero(meas.station == k)
        st = stations[k]
        pr = predict(P[meas.sensor[idx]], meas.axis[idx], T_wd, st.T_world_station, st.calibration, st.generation)
        r[idx] = wrap_angle(pr.angles - meas.angle[idx])
    return r


class _BA:
    """Sparse bundle-adjustment problem in local charts around the initial estimates.

    Parameters: 6 per free station then 6 per active sample, each ``[omega, tau]`` with
    ``R = R0 Exp(omega)`` and ``t = t0 + tau`` (world).  Evaluation is vectorised per station.
    """

    def __init__(self, P, stations, free, active, meas_rows, ups, T_dev, sigma, g_sigma, huber_k, gauge,
                 gravity_used):
        self.P, self.stations, self.free, self.active = P, stations, free, active
        self.sigma, self.g_sigma, self.k = sigma, g_sigma, huber_k
        self.gauge, self.gravity_used = gauge, gravity_used
        self.T_st0 = {k: stations[k].T_world_station for k in free}
        self.T_dev0 = {i: T_dev[i] for i in active}
        self.station_offset = {k: 6 * j for j, k in enumerate(free)}
        self.device_offset = {i: 6 * (len(free) + j) for j, i in enumerate(active)}
        self.n_params = 6 * (len(free) + len(active))
        self.slot = {i: j for j, i in enumerate(active)}
        self.R0 = np.stack([T_dev[i].R for i in active])
        self.t0 = np.stack([T_dev[i].t for i in active])
        # measurements grouped by station, with the slot of their sample
        groups: dict[int, list] = {}
        for i, m in meas_rows:
            for k in m.stations():
                sel = m.station == k
                groups.setdefault(k, []).append((np.full(int(sel.sum()), self.slot[i]), m.sensor[sel], m.axis[sel],
                                                 m.angle[sel]))
        self.groups = {k: tuple(np.concatenate([g[c] for g in v]) for c in range(4)) for k, v in groups.items()}
        self.n_angle_rows = sum(g[0].size for g in self.groups.values())
        self.ups = [ups.get(i) for i in active]
        self.x = np.zeros(self.n_params)
        if gauge:
            up0 = self.ups[0]
            self.heading_axis = _heading_axis(up0) if up0 is not None else np.array([1.0, 0.0, 0.0])

    # ---- charts ----
    def station_pose(self, k: int, x: ArrayF | None = None) -> Transform:
        x = self.x if x is None else x
        if k not in self.station_offset:
            return self.stations[k].T_world_station
        o = self.station_offset[k]
        T0 = self.T_st0[k]
        return Transform(T0.R @ so3_exp(x[o:o + 3]), T0.t + x[o + 3:o + 6])

    def device_pose(self, i: int, x: ArrayF | None = None) -> Transform:
        x = self.x if x is None else x
        o = self.device_offset[i]
        T0 = self.T_dev0[i]
        return Transform(T0.R @ so3_exp(x[o:o + 3]), T0.t + x[o + 3:o + 6])

    def apply(self, x: ArrayF) -> None:
        self.x = x.copy()

    def _robust(self, e: ArrayF) -> tuple[ArrayF, ArrayF]:
        """sqrt-Huber: returns r' with r'^2/2 = huber(e) and dr'/de."""
        a = np.abs(e)
        k = self.k
        big = a > k
        root = np.sqrt(np.maximum(2 * k * a - k * k, 1e-300))
        out = np.where(big, np.sign(e) * root, e)
        d = np.where(big, k / root, 1.0)
        return out, d

    def _evaluate(self, x: ArrayF, want_jac: bool):
        n_act = len(self.active)
        dev_x = x[6 * len(self.free):].reshape(n_act, 6)
        Rd = self.R0 @ so3_exp_batch(dev_x[:, :3])
        td = self.t0 + dev_x[:, 3:]
        Jr_d = so3_right_jacobian_batch(dev_x[:, :3]) if want_jac else None
        rows_r: list[ArrayF] = []
        J_rows, J_cols, J_vals = [], [], []
        row0 = 0
        for k, (slot, sensor, axis, angle) in self.groups.items():
            st = self.stations[k]
            Ts = self.station_pose(k, x)
            Pd = self.P[sensor]
            Pw = np.einsum("nij,nj->ni", Rd[slot], Pd) + td[slot]
            Ps = (Pw - Ts.t) @ Ts.R
            model = model_for(st.generation)
            if want_jac:
                ang, Jp = model.angles_and_jacobian(Ps, st.calibration, axis)
            else:
                ang, Jp = model.angles(Ps, st.calibration, axis), None
            e = wrap_angle(ang - angle) / self.sigma
            rr, dr = self._robust(e)
            rows_r.append(rr)
            n = e.size
            if want_jac:
                scale = (dr / self.sigma)[:, None]
                g_world = Jp @ Ts.R.T
                g_dev = np.einsum("ni,nij->nj", g_world, Rd[slot])
                J_om = np.einsum("ni,nij->nj", np.cross(Pd, g_dev), Jr_d[slot])
                rows = row0 + np.arange(n)
                cols_d = 6 * len(self.free) + 6 * slot
                self._put_rows(J_rows, J_cols, J_vals, rows, cols_d, np.hstack([J_om, g_world]) * scale)
                if k in self.station_offset:
                    os_ = self.station_offset[k]
                    Jr_s = so3_right_jacobian(x[os_:os_ + 3])
                    Js = np.hstack([np.cross(Jp, Ps) @ Jr_s, -g_world]) * scale
                    self._put_rows(J_rows, J_cols, J_vals, rows, np.full(n, os_), Js)
            row0 += n
        # gravity: up predicted in the device frame vs. measured
        if self.gravity_used:
            for j, u in enumerate(self.ups):
                if u is None:
                    continue
                gs = self.g_sigma[self.active[j]]
                up_pred = Rd[j].T @ np.array([0.0, 0.0, 1.0])
                rows_r.append((up_pred - u) / gs)
                if want_jac:
                    Jg = skew(up_pred) @ Jr_d[j] / gs
                    od = 6 * len(self.free) + 6 * j
                    self._put(J_rows, J_cols, J_vals, row0 + np.arange(3), od, Jg)
                row0 += 3
        # gauge priors on sample 0 (position; heading if gravity, else the whole rotation)
        if self.gauge:
            od = 6 * len(self.free)
            rows_r.append(x[od + 3:od + 6] / _PRIOR_SIGMA)
            if want_jac:
                self._put(J_rows, J_cols, J_vals, row0 + np.arange(3), od + 3, np.eye(3) / _PRIOR_SIGMA)
            row0 += 3
            if self.gravity_used:
                h_w = Rd[0] @ self.heading_axis
                rows_r.append(np.array([h_w[1] / _PRIOR_SIGMA]))
                if want_jac:
                    dh = (-Rd[0] @ skew(self.heading_axis) @ Jr_d[0])[1:2]
                    self._put(J_rows, J_cols, J_vals, np.array([row0]), od, dh / _PRIOR_SIGMA)
                row0 += 1
            else:
                rows_r.append(x[od:od + 3] / _PRIOR_SIGMA)
                if want_jac:
                    self._put(J_rows, J_cols, J_vals, row0 + np.arange(3), od, np.eye(3) / _PRIOR_SIGMA)
                row0 += 3
        r = np.concatenate(rows_r)
        if not want_jac:
            return r, None
        J = sp.csr_matrix((np.concatenate(J_vals), (np.concatenate(J_rows), np.concatenate(J_cols))),
                          shape=(row0, self.n_params))
        return r, J

    @staticmethod
    def _put(R, C, V, rows, col0, block):
        nr, nc = block.shape
        R.append(np.repeat(rows, nc))
        C.append(np.tile(col0 + np.arange(nc), nr))
        V.append(block.reshape(-1))

    @staticmethod
    def _put_rows(R, C, V, rows, col0_per_row, block):
        nr, nc = block.shape
        R.append(np.repeat(rows, nc))
        C.append((col0_per_row[:, None] + np.arange(nc)[None, :]).reshape(-1))
        V.append(block.reshape(-1))

    def residuals(self, x: ArrayF) -> ArrayF:
        return self._evaluate(x, False)[0]

    def jacobian(self, x: ArrayF):
        return self._evaluate(x, True)[1]

    def solve(self, max_iterations: int = 50) -> tuple[ArrayF, bool, int, float]:
        """Levenberg-Marquardt on the sparse normal equations (dense Cholesky: H is small).

        :return: (x, converged, iterations, final cost)."""
        x = np.zeros(self.n_params)
        r, J = self._evaluate(x, True)
        cost = 0.5 * float(r @ r)
        lam = 1e-4
        converged = False
        it = 0
        for it in range(1, max_iterations + 1):
            H = (J.T @ J).toarray()
            g = J.T @ r
            d = np.maximum(np.diag(H), 1e-12)
            # Jacobi equilibration: the gauge priors make H's diagonal span ~1e14
            s_ = 1.0 / np.sqrt(d)
            Hs = H * s_[:, None] * s_[None, :]
            Hs[np.abs(Hs) < 1e-200] = 0.0  # no subnormals (they make the factorisation crawl)
            accepted = False
            for _ in range(12):
                try:
                    c, low = cho_factor(Hs + lam * np.eye(len(d)))
                    dx = -s_ * cho_solve((c, low), s_ * g)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
                r_new = self._evaluate(x + dx, False)[0]
                cost_new = 0.5 * float(r_new @ r_new)
                if np.isfinite(cost_new) and cost_new <= cost:
                    accepted = True
                    break
                lam *= 10
            if not accepted:
                converged = True
                break
            x = x + dx
            decrease = cost - cost_new
            cost = cost_new
            lam = max(lam / 10, 1e-12)
            r, J = self._evaluate(x, True)
            if decrease < 1e-9 * max(cost, 1.0) or float(dx @ (H @ dx)) < 1e-8:
                converged = True
                break
        self.x = x
        return x, converged, it, cost


# ---------------------------------------------------------------------------------------------------
# moved stations


@dataclass(frozen=True)
class StationCheck:
    rms_rad: float  # robust RMS (1.4826 x median |r|) of the station's residuals, device posed by the trusted stations
    measurements: int
    moved: bool


def check_and_resolve_moved_stations(
    samples: Sequence[GeometrySample],
    points_device: npt.ArrayLike,
    stations: Mapping[int, StationModel],
    sigma_rad: float = 1e-4,
    threshold_sigmas: float = 5.0,
    normals_device: npt.ArrayLike | None = None,
    static: bool = False,
) -> tuple[dict[int, Transform], dict[int, StationCheck]]:
    """Check saved station poses against new samples and re-solve the stations that moved.

    Every pair of posed stations is tested: the device is solved from the two stations' angles only
    and the pair is *consistent* if each station's robust residual RMS (1.4826 x the median absolute
    residual, blind to the few outliers a real capture holds) is below ``threshold_sigmas * sigma_rad``.  The
    largest set of mutually consistent stations is trusted; the others are flagged moved.  With two
    stations that disagree, the one whose single-station device pose disagrees with the
    accelerometer's gravity is taken as moved; if that cannot decide, both are flagged and nothing
    is re-solved (a :class:`StationMovedWarning` says so).  Moved stations are re-solved with the
    trusted ones held fixed, each with a :class:`StationMovedWarning`.

    :return: (``T_world_station`` for every posed station, updated where re-solved; per-station
        checks: RMS of the station's residuals with the device posed by the trusted stations).
    """
    from itertools import combinations

    P = np.asarray(points_device, float)
    posed = {k: st for k, st in stations.items() if st.T_world_station is not None and st.calibration is not None}
    metas = [_clean(s.meas, len(P), set(posed)) for s in samples]
    ups = [_up_from_accel(s.accel_device) for s in samples]
    if static:
        metas = [AngleMeasurements.concatenate(metas)]
        good = [u for u in ups if u is not None]
        ups = [(_up_from_accel(np.mean(good, axis=0)) if good else None)]
    opts = PoseSolverOptions(sigma_rad=sigma_rad)
    thr = threshold_sigmas * sigma_rad
    keys = sorted(k for k in posed if any(k in m.stations() for m in metas))

    def solve_with(subset):
        sub = {k: posed[k] for k in subset}
        out = []
        for m in metas:
            mm = m.select(np.isin(m.station, list(subset)))
            if len(mm) == 0:
                out.append(None)
                continue
            sol = solve_pose(mm, P, sub, None, opts, normals_device)
            out.append(sol.T_world_device if sol.T_world_device is not None else None)
        return out

    def station_rms(k, dev_poses):
        # robust: 1.4826 x the median |residual| (the RMS of Gaussian residuals), so that the few
        # reflections and outliers the pose solve itself rejects do not make a station look moved,
        # while a moved station, off on most of its measurements, still does
        rs = [_angle_residuals(P, Td, m.select(m.station == k), posed)
              for m, Td in zip(metas, dev_poses) if Td is not None and k in m.stations()]
        if not rs:
            return float("nan"), 0
        r = np.concatenate(rs)
        return float(1.4826 * np.median(np.abs(r))), int(r.size)

    consistent: dict[tuple[int, int], bool] = {}
    for a, b in combinations(keys, 2):
        poses = solve_with((a, b))
        rms = [station_rms(k, poses)[0] for k in (a, b)]
        consistent[(a, b)] = all(np.isfinite(v) and v < thr for v in rms)
    trusted: tuple[int, ...] = ()
    for size in range(len(keys), 0, -1):
        for subset in combinations(keys, size):
            if all(consistent[p] for p in combinations(subset, 2)):
                trusted = subset
                break
        if trusted:
            break
    if len(keys) == 2 and len(trusted) == 1 and not consistent[(keys[0], keys[1])]:
        # a tie between two stations: let gravity decide
        tilt = {}
        for k in keys:
            errs = []
            for Td, u in zip(solve_with((k,)), ups):
                if Td is not None and u is not None:
                    errs.append(np.arccos(np.clip((Td.R.T @ np.array([0.0, 0.0, 1.0])) @ u, -1, 1)))
            if errs:
                tilt[k] = float(np.median(errs))
        if len(tilt) == 2:
            worse, better = max(tilt, key=tilt.get), min(tilt, key=tilt.get)
            trusted = (better,) if tilt[worse] > 3 * max(tilt[better], np.radians(0.2)) else ()
        else:
            trusted = ()
    dev = solve_with(trusted) if trusted else [None] * len(metas)
    checks = {}
    for k in keys:
        rms, n = station_rms(k, dev)
        checks[k] = StationCheck(rms, n, k not in trusted)
    moved = [k for k in keys if k not in trusted]
    result = {k: st.T_world_station for k, st in posed.items()}
    if not moved:
        return result, checks
    if not trusted:
        warnings.warn(StationMovedWarning(f"stations {moved} disagree and none can be trusted; "
                                          "re-solve the whole geometry"), stacklevel=2)
        return result, checks
    fixed = {k: posed[k].T_world_station for k in trusted}
    models = {k: StationModel(st.generation, st.calibration, None) for k, st in posed.items()}
    sol = solve_station_geometry(samples, P, models, sigma_rad=sigma_rad, normals_device=normals_device,
                                 static=static, fixed_stations=fixed)
    for k in moved:
        if k in sol.T_world_station and k not in fixed:
            old, new = posed[k].T_world_station, sol.T_world_station[k]
            warnings.warn(StationMovedWarning(
                f"station {k} moved by {old.distance_to(new) * 1e3:.1f} mm / "
                f"{np.degrees(old.rotation_angle_to(new)):.2f} deg; re-solved"), stacklevel=2)
            result[k] = new
        else:
            warnings.warn(StationMovedWarning(f"station {k} moved and could not be re-solved: {sol.message}"),
                          stacklevel=2)
    return result, checks
