"""Per-sweep device pose: robust nonlinear least squares over all current angles from all stations.

:func:`solve_pose` is one solve: it validates the input, drops unusable measurements with a reason,
warm-starts from a given pose (or initialises by PnP from the best-seen station), refines with a
Huber-robust LM on the calibrated models, rejects gross outliers and re-solves, and returns a
:class:`PoseSolution` with a :class:`PoseStatus`, the pose, its covariance, residual RMS and the
sensors used per station.  It never raises for bad data: every problem is a status.

Tracking over sweeps (warm start from the last good pose, fall-back to initialisation after a loss,
motion compensation, still averaging) is not done here: it is
:class:`survive_py.tracking.device_tracker.DeviceTracker`, which calls :func:`solve_pose` (this package
does not import ``survive_py``).

Pose convention: ``T_world_device`` maps device coordinates into the world.  ``covariance`` is the
6x6 covariance of the right-perturbation tangent ``[omega (rad), v (m)]`` (body frame, rotation
first) - the same convention as a GTSAM Pose3 marginal.  ``position_covariance_world`` rotates the
translation block into world axes.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from solver.measurements import AngleMeasurements, StationModel
from solver.pnp_init import InitStatus, initialise_from_station
from solver.pose_refine import refine_pose
from solver.se3 import Transform

ArrayF = npt.NDArray[np.float64]


class PoseStatus(enum.Enum):
    OK = "ok"  # converged, residuals plausible, pose observable
    REINITIALISED = "reinitialised"  # OK, but started from a fresh PnP initialisation (start or after a loss)
    AMBIGUOUS = "ambiguous"  # initialisation found several equally good poses; best returned, do not trust
    TOO_FEW_MEASUREMENTS = "too_few_measurements"
    NO_USABLE_STATION = "no_usable_station"  # every seen station lacks a calibration or a pose
    INVALID_INPUT = "invalid_input"  # malformed arrays (shapes, non-finite sensor model or initial pose)
    INIT_FAILED = "init_failed"  # no warm start and PnP did not produce a pose
    NOT_CONVERGED = "not_converged"
    HIGH_RESIDUAL = "high_residual"  # converged but the residual RMS is implausible for the noise
    DEGENERATE = "degenerate"  # the pose is not observable from these measurements

    @property
    def ok(self) -> bool:
        return self in (PoseStatus.OK, PoseStatus.REINITIALISED)


@dataclass(frozen=True)
class PoseSolverOptions:
    sigma_rad: float = 1e-4  # angle noise (rad) used for weights, covariance and gates
    huber_k: float = 3.0  # Huber threshold in sigmas
    outlier_sigmas: float = 6.0  # after the robust solve, drop |r| > this * robust sigma, re-solve
    min_measurements: int = 8  # libsurvive's required-meas default
    max_rms_sigmas: float = 5.0  # HIGH_RESIDUAL if inlier RMS > this * sigma_rad
    max_condition: float = 1e10  # DEGENERATE if J^T W J is worse conditioned
    max_iterations: int = 40
    min_init_sensors: int = 4


@dataclass(frozen=True)
class PoseSolution:
    status: PoseStatus
    T_world_device: Transform | None
    covariance: ArrayF | None = None  # (6, 6), tangent [omega, v], right perturbation
    residual_rms_rad: float = float("nan")  # over the inliers used
    sensors_used: dict[int, int] = field(default_factory=dict)  # station key -> distinct sensors used
    measurements_used: int = 0
    inlier_mask: npt.NDArray[np.bool_] | None = None  # (M,) over the input measurements
    per_station_rms_rad: dict[int, float] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)  # reason -> count of input measurements
    skipped_stations: dict[int, str] = field(default_factory=dict)  # station key -> reason
    iterations: int = 0
    initialised_from: int | None = None  # station key used for PnP, if any
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status.ok

    def position_covariance_world(self) -> ArrayF | None:
        """3x3 covariance (m^2) of the device origin in world axes."""
        if self.covariance is None or self.T_world_device is None:
            return None
        R = self.T_world_device.R
        return R @ self.covariance[3:, 3:] @ R.T


def _clean(points_device: ArrayF, meas: AngleMeasurements, stations: Mapping[int, StationModel]
           ) -> tuple[npt.NDArray[np.bool_], dict[str, int], dict[int, str]]:
    dropped: dict[str, int] = {}
    skipped: dict[int, str] = {}
    keep = np.ones(len(meas), bool)

    def drop(mask: npt.NDArray[np.bool_], reason: str) -> None:
        n = int(np.sum(mask & keep))
        if n:
            dropped[reason] = dropped.get(reason, 0) + n
        keep[mask] = False

    drop(~np.isfinite(meas.angle), "non_finite_angle")
    drop((meas.axis != 0) & (meas.axis != 1), "bad_axis")
    drop((meas.sensor < 0) | (meas.sensor >= len(points_device)), "bad_sensor_index")
    for key in meas.stations():
        sel = meas.station == key
        st = stations.get(key)
        if st is None:
            skipped[key] = "unknown station"
        elif st.calibration is None:
            skipped[key] = "no calibration yet"
        elif st.T_world_station is None:
            skipped[key] = "station pose not solved"
        elif st.generation not in (1, 2):
            skipped[key] = f"bad generation {st.generation}"
        else:
            continue
        drop(sel, "station_unusable")
    return keep, dropped, skipped


def solve_pose(meas: AngleMeasurements, points_device: npt.ArrayLike, stations: Mapping[int, StationModel],
               T_init: Transform | None = None, options: PoseSolverOptions = PoseSolverOptions(),
               normals_device: npt.ArrayLike | None = None) -> PoseSolution:
    """One robust pose solve from the angles of one sweep (or a short window) of all stations.

    :param meas: the current angles (any stations, both axes, NaN allowed: dropped with a count).
    :param points_device: (S, 3) sensor model, device frame (m).
    :param stations: station key -> :class:`StationModel`; stations without calibration or pose are
        skipped (listed in ``skipped_stations``).
    :param T_init: warm start (e.g. the previous sweep's pose); None -> PnP from the station that
        sees the most sensors on both axes.
    :param normals_device: optional (S, 3) sensor normals (help PnP reject mirror poses).
    """
    try:
        return _solve_pose(meas, points_device, stations, T_init, options, normals_device)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
        return PoseSolution(PoseStatus.INVALID_INPUT, None, message=f"{type(exc).__name__}: {exc}")


def _solve_pose(meas: AngleMeasurements, points_device: npt.ArrayLike, stations: Mapping[int, StationModel],
                T_init: Transform | None, opt: PoseSolverOptions,
                normals_device: npt.ArrayLike | None) -> PoseSolution:
    P = np.asarray(points_device, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0 or not np.all(np.isfinite(P)):
        return PoseSolution(PoseStatus.INVALID_INPUT, None, message="points_device must be a finite (S, 3) array")
    if T_init is not None and not (np.all(np.isfinite(T_init.R)) and np.all(np.isfinite(T_init.t))):
        return PoseSolution(PoseStatus.INVALID_INPUT, None, message="T_init is not finite")
    keep, dropped, skipped = _clean(P, meas, stations)
    used = meas.select(keep)
    base = dict(dropped=dropped, skipped_stations=skipped)
    if len(used) == 0 and skipped:
        return PoseSolution(PoseStatus.NO_USABLE_STATION, None,
                            message="no measurement from a usable station: "
                                    + "; ".join(f"{k}: {v}" for k, v in skipped.items()), **base)
    if len(used) < opt.min_measurements:
        return PoseSolution(PoseStatus.TOO_FEW_MEASUREMENTS, None, measurements_used=len(used),
                            message=f"{len(used)} usable measurements, need {opt.min_measurements}", **base)

    init_from = None
    init_status = None
    if T_init is None:
        # PnP from the station that sees the most sensors on both axes
        best_key, best_n = None, -1
        for key in used.stations():
            n = len(used.axis_pairs(key)[0])
            if n > best_n:
                best_key, best_n = key, n
        assert best_key is not None
        st = stations[best_key]
        init = initialise_from_station(P, used, best_key, st, normals_device, sigma_rad=opt.sigma_rad,
                                       min_sensors=opt.min_init_sensors)
        if not init.ok or init.T_station_device is None:
            status = PoseStatus.TOO_FEW_MEASUREMENTS if init.status == InitStatus.TOO_FEW_SENSORS \
                else PoseStatus.INIT_FAILED
            return PoseSolution(status, None, measurements_used=len(used),
                                message=f"initialisation from station {best_key}: {init.status.value} {init.message}",
                                initialised_from=best_key, **base)
        assert st.T_world_station is not None
        T_init = st.T_world_station @ init.T_station_device
        init_from, init_status = best_key, init.status

    res = refine_pose(T_init, P, used, stations, opt.sigma_rad, opt.huber_k, opt.max_iterations)
    # gross-outlier rejection against a robust scale, then a final solve on the inliers
    r = res.residuals
    mad_sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    scale = max(opt.sigma_rad, mad_sigma)
    inl = np.abs(r) <= opt.outlier_sigmas * scale
    if not np.all(inl) and np.sum(inl) >= opt.min_measurements:
        res = refine_pose(res.T_world_device, P, used.select(inl), stations, opt.sigma_rad, opt.huber_k,
                          opt.max_iterations)
        used_in = used.select(inl)
    else:
        used_in = used
        inl = np.ones(len(used), bool)
    inlier_mask = np.zeros(len(meas), bool)
    inlier_mask[np.flatnonzero(keep)[inl]] = True
    rms = float(np.sqrt(np.mean(res.residuals ** 2)))
    sensors_used = {k: int(np.unique(used_in.sensor[used_in.station == k]).size) for k in used_in.stations()}
    per_rms = {k: float(np.sqrt(np.mean(res.residuals[used_in.station == k] ** 2))) for k in used_in.stations()}
    if not np.sum(inl) >= opt.min_measurements:
        status = PoseStatus.TOO_FEW_MEASUREMENTS
    elif res.covariance is None or res.condition > opt.max_condition:
        status = PoseStatus.DEGENERATE
    elif not res.converged:
        status = PoseStatus.NOT_CONVERGED
    elif rms > opt.max_rms_sigmas * opt.sigma_rad:
        status = PoseStatus.HIGH_RESIDUAL
    elif init_status == InitStatus.AMBIGUOUS:
        status = PoseStatus.AMBIGUOUS
    elif init_from is not None:
        status = PoseStatus.REINITIALISED
    else:
        status = PoseStatus.OK
    n_out = int(np.sum(~inl))
    if n_out:
        dropped = dict(dropped)
        dropped["outlier"] = n_out
    return PoseSolution(status, res.T_world_device, res.covariance if status != PoseStatus.DEGENERATE else None,
                        rms, sensors_used, int(np.sum(inl)), inlier_mask, per_rms, dropped, skipped,
                        res.iterations, init_from, "")
