"""Solving every base station's pose from a stationary or slowly moving device (the method is
described in :mod:`solver.geometry`, the facade that re-exports this module)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from solver.geometry_bundle import _BA, _to_body_tangent
from solver.geometry_types import (
    ArrayF,
    GeometrySample,
    GeometrySolution,
    GeometryStatus,
    WorldFrameSpec,
    _angle_residuals,
    _clean,
    _level_rotation,
    _up_from_accel,
)
from solver.measurements import AngleMeasurements, StationModel
from solver.pnp_init import initialise_from_station
from solver.pose_solver import PoseSolution, PoseSolverOptions, solve_pose
from solver.se3 import Transform, so3_exp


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
    accel_bias_sigma: float | None = None,
) -> GeometrySolution:
    """Solve every station's pose in the world frame (see the module docstring).

    :param stations: key -> StationModel; only ``generation`` and ``calibration`` are used (poses
        are solved), except for keys in ``fixed_stations``.
    :param gravity_sigma_rad: direction noise (rad) of one sample's accelerometer mean; with
        ``static=True`` the mean over all samples is used with ``gravity_sigma_rad / sqrt(n)``.
    :param accel_bias_sigma: model the accelerometer's *bias* (device frame, g: the readings'
        units at rest), with a zero-mean prior of this sigma, when at least two samples (not
        ``static``) have an accelerometer reading: a constant bias turns with the device, so stops in
        different attitudes tell it from the world's tilt.  Unmodelled (None, or one attitude), a
        bias tilts the world by about ``|bias| / 1 g`` rad.  The estimate is the solution's
        ``accel_bias_device``.
    :param fixed_stations: stations whose ``T_world_station`` is known and held fixed; then they
        define the world (no gauge priors, ``world`` is ignored) - used to re-solve moved stations.
    :return: a :class:`GeometrySolution`; bad data gives a status, never an exception.
    """
    try:
        return _solve(samples, points_device, stations, world, sigma_rad, gravity_sigma_rad, normals_device,
                      static, dict(fixed_stations or {}), huber_k, outlier_sigmas, max_iterations, accel_bias_sigma)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return GeometrySolution(GeometryStatus.INVALID_INPUT, message=f"{type(exc).__name__}: {exc}")


def _posed(st: StationModel) -> Transform:
    assert st.T_world_station is not None
    return st.T_world_station


def _unusable(stations: Mapping[int, StationModel]) -> dict[int, str]:
    """Stations that cannot be solved whatever the samples, and why."""
    out: dict[int, str] = {}
    for k, st in stations.items():
        if st.calibration is None:
            out[k] = "no calibration yet"
        elif st.generation not in (1, 2):
            out[k] = f"bad generation {st.generation}"
    return out


class _Inputs:
    """The cleaned problem: per-sample measurements and up vectors (one merged sample when
    ``static``), which stations are usable, to be solved (``free``) or held (``fixed``)."""

    def __init__(self, samples, P, stations, fixed, g_sigma, static) -> None:
        self.unsolved = _unusable(stations)
        usable = {k for k in stations if k not in self.unsolved} | set(fixed)
        self.usable = usable
        metas = [_clean(s.meas, len(P), usable) for s in samples]
        ups = [_up_from_accel(s.accel_device) for s in samples]
        g_sigmas = [g_sigma] * len(samples)
        if static:
            metas = [AngleMeasurements.concatenate(metas)]
            good = [u for u in ups if u is not None]
            ups = [(_up_from_accel(np.mean(good, axis=0)) if good else None)]
            g_sigmas = [g_sigma / np.sqrt(max(len(good), 1))]  # the mean of n independent readings
        self.metas, self.ups, self.g_sigmas = metas, ups, g_sigmas
        seen = set().union(*[set(m.stations()) for m in metas])
        for k in sorted(usable - seen - set(fixed)):
            self.unsolved[k] = "never seen"
        self.free = sorted((usable & seen) - set(fixed))
        self.models = {k: stations[k] if k in stations else StationModel(1) for k in usable}


def _initialise(P, inp: _Inputs, fixed, normals, sigma, gauge):
    """Step 1: sample 0 from gravity (with a gauge), stations by PnP from a posed sample, samples by
    the pose solver, until nothing new connects.  Returns (device poses, station poses).  Each
    solve runs first on the sample's channel means (``AngleMeasurements.channel_means``: a still
    stop's 2400 hits are some 32 channels), and on all its hits only when that fails; the
    adjustment then starts from these poses with every hit."""
    models = inp.models
    metas = [m.channel_means() for m in inp.metas]
    n_s = len(metas)
    T_dev: list[Transform | None] = [None] * n_s
    T_st: dict[int, Transform] = dict(fixed)
    if gauge:
        u0 = inp.ups[0]
        T_dev[0] = Transform(_level_rotation(u0) if u0 is not None else np.eye(3), np.zeros(3))
    opts = PoseSolverOptions(sigma_rad=sigma, min_measurements=8)
    progress = True
    while progress:
        progress = False
        for k in inp.free:
            if k in T_st:
                continue
            for i in range(n_s):
                Td = T_dev[i]
                if Td is None or k not in metas[i].stations():
                    continue
                init = initialise_from_station(P, metas[i], k, models[k], normals, sigma_rad=sigma)
                if not init.ok:
                    init = initialise_from_station(P, inp.metas[i], k, models[k], normals, sigma_rad=sigma)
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
            # warm start from the nearest solved sample (slowly moving device), else PnP
            solved = [j for j in range(n_s) if T_dev[j] is not None]
            sol: PoseSolution | None = None
            for m in (metas[i], inp.metas[i]):  # the channel means, else every hit
                mi = m.select(np.isin(m.station, list(known)))
                sol = None
                if solved:
                    near = min(solved, key=lambda j: abs(j - i))
                    sol = solve_pose(mi, P, known, T_dev[near], opts, normals)
                if sol is None or not sol.ok:
                    sol = solve_pose(mi, P, known, None, opts, normals)
                if sol.ok:
                    break
            if sol is not None and sol.ok and sol.T_world_device is not None:
                T_dev[i] = sol.T_world_device
                progress = True
    return T_dev, T_st


def _covariances(problem: _BA, x_sol, free, stations_all) -> tuple[dict[int, ArrayF], ArrayF | None]:
    """6x6 tangent covariances of the solved stations, and the 3x3 of the accelerometer bias (None
    when it is not modelled), from the adjustment's normal equations."""
    cov: dict[int, ArrayF] = {}
    try:
        C = problem.covariance(x_sol).astype(np.float64)
    except np.linalg.LinAlgError:
        return cov, None
    for k in free:
        cov[k] = _to_body_tangent(problem.station_covariance(k, C, x_sol), stations_all[k].T_world_station.R)
    bias_cov = None
    if problem.bias_sigma is not None:
        o = problem.bias_offset
        bias_cov = C[o:o + 3, o:o + 3].copy()
    return cov, bias_cov


def _residual_stats(P, meas_rows, inlier, T_dev, stations_all) -> tuple[dict[int, float], dict[int, int]]:
    """Per station: RMS (rad) and count of the inlier angle residuals."""
    sq: dict[int, list[ArrayF]] = {}
    for i, m in meas_rows:
        mm = m.select(inlier[i])
        r = _angle_residuals(P, T_dev[i], mm, stations_all)
        for k in mm.stations():
            sq.setdefault(k, []).append(r[mm.station == k])
    rms: dict[int, float] = {}
    used: dict[int, int] = {}
    for k, parts in sq.items():
        allr = np.concatenate(parts)
        rms[k] = float(np.sqrt(np.mean(allr ** 2)))
        used[k] = int(allr.size)
    return rms, used


def _world_transform(world: WorldFrameSpec, free, stations_all) -> Transform | str:
    """T_world_solved for the world convention (with a gauge), or why it cannot be made."""
    T_fix = Transform.identity()
    if world.origin == "first_station":
        ref = world.reference_station if world.reference_station is not None else min(free)
        if ref not in stations_all:
            return f"reference station {ref} was not solved"
        Tr = stations_all[ref].T_world_station
        d = Tr.R @ np.array([0.0, 0.0, -1.0])
        psi = float(np.arctan2(d[1], d[0]))
        Rz = so3_exp([0.0, 0.0, -psi])
        T_fix = Transform(Rz, -Rz @ Tr.t)
    return Transform(np.eye(3), np.array([0.0, 0.0, world.height_offset_m])) @ T_fix


def _solve(samples, points_device, stations, world, sigma, g_sigma, normals, static, fixed, huber_k,
           outlier_sigmas, max_iterations, accel_bias_sigma=None) -> GeometrySolution:
    P = np.asarray(points_device, float)
    if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
        return GeometrySolution(GeometryStatus.INVALID_INPUT, message="points_device must be finite (S, 3)")
    if not samples:
        return GeometrySolution(GeometryStatus.TOO_FEW_MEASUREMENTS, unsolved=_unusable(stations),
                                message="no samples")
    inp = _Inputs(samples, P, stations, fixed, g_sigma, static)
    unsolved, free, models = inp.unsolved, inp.free, inp.models
    if not free and not fixed:
        return GeometrySolution(GeometryStatus.TOO_FEW_MEASUREMENTS, unsolved=unsolved,
                                message="no calibrated station was seen")

    # ---------- 1. initialisation ----------
    gauge = not fixed
    gravity_used = any(u is not None for u in inp.ups)
    T_dev, T_st = _initialise(P, inp, fixed, normals, sigma, gauge)
    for k in free:
        if k not in T_st:
            unsolved[k] = "could not be initialised (too few sensors seen together with a solved frame)"
    free = [k for k in free if k in T_st]
    active = [i for i in range(len(inp.metas)) if T_dev[i] is not None]
    if not free and not fixed:
        return GeometrySolution(GeometryStatus.TOO_FEW_MEASUREMENTS, unsolved=unsolved,
                                message="no station could be initialised")
    if gauge and 0 not in active:
        return GeometrySolution(GeometryStatus.INVALID_INPUT, message="sample 0 could not be used")

    # ---------- 2. bundle adjustment, 3. once more without the gross outliers ----------
    stations_all = {k: StationModel(models[k].generation, models[k].calibration, T_st[k]) for k in T_st}
    meas_rows = [(i, inp.metas[i].select(np.isin(inp.metas[i].station, list(stations_all)))) for i in active]
    inlier = {i: np.ones(len(m), bool) for i, m in meas_rows}
    n_out = 0
    with_up = sum(inp.ups[i] is not None for i in active)
    bias_sigma = accel_bias_sigma if (accel_bias_sigma is not None and not static and with_up >= 2) else None
    for _round in range(2):
        problem = _BA(P, stations_all, free, active, [(i, m.select(inlier[i])) for i, m in meas_rows],
                      {i: inp.ups[i] for i in active}, T_dev, sigma, {i: inp.g_sigmas[i] for i in active}, huber_k,
                      gauge, gravity_used, bias_sigma)
        if problem.n_angle_rows < 6:
            return GeometrySolution(GeometryStatus.TOO_FEW_MEASUREMENTS, unsolved=unsolved,
                                    message="too few measurements for the adjustment")
        x_sol, converged, n_iter, final_cost = problem.solve(max_iterations)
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

    cov, bias_cov = _covariances(problem, x_sol, free, stations_all)
    rms, used = _residual_stats(P, meas_rows, inlier, T_dev, stations_all)

    # ---------- world frame ----------
    T_fix = Transform.identity()
    if gauge:
        T = _world_transform(world, free, stations_all)
        if isinstance(T, str):
            return GeometrySolution(GeometryStatus.INVALID_INPUT, unsolved=unsolved, message=T)
        T_fix = T
    out_st = {k: T_fix @ _posed(stations_all[k]) for k in free}
    if not gauge:
        out_st.update({k: fixed[k] for k in fixed})
    dev_out = [None if T is None else T_fix @ T for T in T_dev]

    if not converged:
        status = GeometryStatus.NOT_CONVERGED
    elif any(v > 5 * sigma for k, v in rms.items() if k in free):
        status = GeometryStatus.HIGH_RESIDUAL
    elif any(k in unsolved for k in inp.usable) or any(k in unsolved for k in stations):
        status = GeometryStatus.PARTIAL
    elif gauge and not gravity_used:
        status = GeometryStatus.NO_GRAVITY
    else:
        status = GeometryStatus.OK
    return GeometrySolution(status, out_st, cov, dev_out, rms, used, unsolved, world, gravity_used, n_out,
                            message=f"LM: {n_iter} iterations, cost {final_cost:.1f}",
                            accel_bias_device=problem.accel_bias(x_sol), accel_bias_covariance=bias_cov)
