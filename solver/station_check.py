"""Moved base stations: a saved geometry checked against new samples, and the stations that no
longer fit re-solved with the others held fixed (each with a :class:`StationMovedWarning`)."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.geometry_solve import solve_station_geometry
from solver.geometry_types import GeometrySample, StationMovedWarning, _angle_residuals, _clean, _up_from_accel
from solver.measurements import AngleMeasurements, StationModel
from solver.pose_solver import PoseSolverOptions, solve_pose
from solver.se3 import Transform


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
    pose_of: dict[int, Transform] = {k: st.T_world_station for k, st in posed.items()
                                     if st.T_world_station is not None}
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
            worse, better = max(tilt, key=lambda j: tilt[j]), min(tilt, key=lambda j: tilt[j])
            trusted = (better,) if tilt[worse] > 3 * max(tilt[better], np.radians(0.2)) else ()
        else:
            trusted = ()
    dev = solve_with(trusted) if trusted else [None] * len(metas)
    checks = {}
    for k in keys:
        rms, n = station_rms(k, dev)
        checks[k] = StationCheck(rms, n, k not in trusted)
    moved = [k for k in keys if k not in trusted]
    result = dict(pose_of)
    if not moved:
        return result, checks
    if not trusted:
        warnings.warn(StationMovedWarning(f"stations {moved} disagree and none can be trusted; "
                                          "re-solve the whole geometry"), stacklevel=2)
        return result, checks
    fixed = {k: pose_of[k] for k in trusted}
    models = {k: StationModel(st.generation, st.calibration, None) for k, st in posed.items()}
    sol = solve_station_geometry(samples, P, models, sigma_rad=sigma_rad, normals_device=normals_device,
                                 static=static, fixed_stations=fixed)
    for k in moved:
        if k in sol.T_world_station and k not in fixed:
            old, new = pose_of[k], sol.T_world_station[k]
            warnings.warn(StationMovedWarning(
                f"station {k} moved by {old.distance_to(new) * 1e3:.1f} mm / "
                f"{np.degrees(old.rotation_angle_to(new)):.2f} deg; re-solved"), stacklevel=2)
            result[k] = new
        else:
            warnings.warn(StationMovedWarning(f"station {k} moved and could not be re-solved: {sol.message}"),
                          stacklevel=2)
    return result, checks
