"""Initialise a device pose from one station: angle pairs -> rays -> PnP -> calibrated refinement.

Works on a single sweep pair (LH1: one x and one y sweep; LH2: one rotor turn, both planes).

Steps
    1. Sensors seen on both axes give exact calibrated rays (:func:`solver.rays.rays_from_angle_pairs`),
       converted to normalised OpenCV image points (camera = station turned 180 deg about X).
    2. Candidate poses: SQPnP and EPnP (>= 4 sensors), IPPE's two solutions if the seen sensors are
       (nearly) coplanar, all P3P roots for exactly 3 sensors, and a RANSAC (SQPnP) solve for >= 6
       sensors against reflections.
    3. Each candidate is refined by robust LM on the full calibrated model using every measurement
       of that station (also single-axis hits); candidates with the device behind the station or with
       seen sensors facing away (if normals are given) are penalised.
    4. The best candidate wins; if a distinct candidate fits nearly as well (delta chi^2 < 25) the
       result is ``AMBIGUOUS`` (best pose returned, all candidates listed).

Result poses are ``T_station_device`` (device frame -> station frame).  Compose with the station's
``T_world_station`` for a world pose.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from solver.calibration_model import LighthouseCalibration
from solver.measurements import AngleMeasurements, StationModel
from solver.pose_refine import refine_pose
from solver.rays import R_CAM_STATION, image_points_from_rays, rays_from_angle_pairs
from solver.se3 import Transform, so3_exp

ArrayF = npt.NDArray[np.float64]

_STATION_KEY = 0
_DISTINCT_ROT = np.radians(2.0)
_DISTINCT_POS = 0.02


class InitStatus(enum.Enum):
    OK = "ok"
    AMBIGUOUS = "ambiguous"  # several poses fit about equally well: best one returned
    TOO_FEW_SENSORS = "too_few_sensors"
    NO_CALIBRATION = "no_calibration"
    INVALID_INPUT = "invalid_input"
    FAILED = "failed"  # no candidate survived


@dataclass(frozen=True)
class PnPCandidate:
    T_station_device: Transform
    rms_rad: float
    chi2: float  # robust cost * 2, sigma units
    facing_away: int  # seen sensors whose normal points away from the station
    method: str


@dataclass(frozen=True)
class InitResult:
    status: InitStatus
    T_station_device: Transform | None
    rms_rad: float = float("nan")
    sensors_used: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    candidates: tuple[PnPCandidate, ...] = ()
    method: str = ""
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status in (InitStatus.OK, InitStatus.AMBIGUOUS)


def _to_transform(rvec: ArrayF, tvec: ArrayF) -> Transform:
    R_cam_dev = so3_exp(np.asarray(rvec, float).reshape(3))
    T_cam_dev = Transform(R_cam_dev, np.asarray(tvec, float).reshape(3))
    R_st_cam = R_CAM_STATION.T
    return Transform(R_st_cam @ T_cam_dev.R, R_st_cam @ T_cam_dev.t)


def _candidates(obj: ArrayF, img: ArrayF, ransac_threshold: float) -> list[tuple[Transform, str]]:
    K = np.eye(3)
    out: list[tuple[Transform, str]] = []
    n = len(obj)

    def generic(flag: int, name: str) -> None:
        try:
            cnt, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, None, flags=flag)
        except cv2.error:
            return
        for rv, tv in zip(rvecs[:cnt], tvecs[:cnt]):
            out.append((_to_transform(rv, tv), name))

    if n == 3:
        try:
            cnt, rvecs, tvecs = cv2.solveP3P(obj, img, K, None, flags=cv2.SOLVEPNP_P3P)
            for rv, tv in zip(rvecs[:cnt], tvecs[:cnt]):
                out.append((_to_transform(rv, tv), "p3p"))
        except cv2.error:
            pass
    generic(cv2.SOLVEPNP_SQPNP, "sqpnp")
    if n >= 4:
        generic(cv2.SOLVEPNP_EPNP, "epnp")
        c = obj - obj.mean(axis=0)
        sv = np.linalg.svd(c, compute_uv=False)
        if sv[0] > 0 and sv[2] / sv[0] < 0.05:
            generic(cv2.SOLVEPNP_IPPE, "ippe")
    if n >= 6:
        try:
            ok, rv, tv, inl = cv2.solvePnPRansac(obj, img, K, None, flags=cv2.SOLVEPNP_SQPNP,
                                                 reprojectionError=ransac_threshold, iterationsCount=200,
                                                 confidence=0.999)
            if ok:
                out.append((_to_transform(rv, tv), "ransac-sqpnp"))
        except cv2.error:
            pass
    return out


def _distinct(a: Transform, b: Transform) -> bool:
    return a.rotation_angle_to(b) > _DISTINCT_ROT or a.distance_to(b) > _DISTINCT_POS


def initialise_from_station(points_device: npt.ArrayLike, meas: AngleMeasurements, station_key: int,
                            station: StationModel, normals_device: npt.ArrayLike | None = None,
                            sigma_rad: float = 1e-4, min_sensors: int = 4,
                            ransac_threshold_rad: float = 2e-3) -> InitResult:
    """Pose of the device relative to one station from that station's measurements in ``meas``.

    :param points_device: (S, 3) sensor positions in the device frame (m).
    :param meas: measurements (any stations; only ``station_key``'s are used).  NaN angles are ignored.
    :param station: the station's generation and calibration (its pose is not used).
    :param normals_device: optional (S, 3) sensor normals, used to reject mirror solutions.
    :param sigma_rad: angle noise (rad) used for the robust refinement and the ambiguity test.
    :param min_sensors: sensors with both axes needed (3 is accepted but usually ``AMBIGUOUS``).
    :param ransac_threshold_rad: RANSAC inlier threshold on normalised image points.
    :return: an :class:`InitResult`; never raises for bad measurement data.
    """
    try:
        P = np.asarray(points_device, float)
        if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)):
            return InitResult(InitStatus.INVALID_INPUT, None, message="points_device must be finite (S, 3)")
        N = None
        if normals_device is not None:
            N = np.asarray(normals_device, float)
            if N.shape != P.shape:
                return InitResult(InitStatus.INVALID_INPUT, None, message="normals_device must match points")
        if station.calibration is None:
            return InitResult(InitStatus.NO_CALIBRATION, None,
                              message=f"station {station_key} has no calibration yet")
        if station.generation not in (1, 2):
            return InitResult(InitStatus.INVALID_INPUT, None, message=f"bad generation {station.generation}")
        mine = meas.select((meas.station == station_key) & meas.well_formed_mask(len(P)))
        ids, pairs = mine.axis_pairs(station_key)
        return _initialise(P, N, mine, ids, pairs, station_key, station.calibration, station.generation,
                           sigma_rad, max(3, min_sensors), ransac_threshold_rad)
    except (ValueError, np.linalg.LinAlgError, cv2.error) as exc:  # defensive: never escape a per-solve call
        return InitResult(InitStatus.FAILED, None, message=f"{type(exc).__name__}: {exc}")


def _initialise(P: ArrayF, N: ArrayF | None, mine: AngleMeasurements, ids: npt.NDArray[np.int64], pairs: ArrayF,
                station_key: int, cal: LighthouseCalibration, generation: int, sigma_rad: float,
                min_sensors: int, ransac_threshold_rad: float) -> InitResult:
    if len(ids) < min_sensors:
        return InitResult(InitStatus.TOO_FEW_SENSORS, None, sensors_used=ids,
                          message=f"{len(ids)} sensors seen on both axes, need {min_sensors}")
    dirs, ok = rays_from_angle_pairs(pairs, cal, generation)
    front = ok & (dirs[:, 2] < -1e-3) if np.any(ok) else ok
    ids, dirs = ids[front], dirs[front]
    if len(ids) < min_sensors:
        return InitResult(InitStatus.TOO_FEW_SENSORS, None, sensors_used=ids,
                          message=f"only {len(ids)} usable rays")
    img = image_points_from_rays(dirs).astype(np.float64)
    obj = P[ids].astype(np.float64)
    cands = _candidates(obj, img, ransac_threshold_rad)
    if not cands:
        return InitResult(InitStatus.FAILED, None, sensors_used=ids, message="PnP found no solution")

    # refine every candidate on the calibrated model (station at the identity)
    local = {_STATION_KEY: StationModel(generation, cal, Transform.identity())}
    m_local = AngleMeasurements(np.full(len(mine), _STATION_KEY), mine.sensor, mine.axis, mine.angle)
    scored: list[PnPCandidate] = []
    for T0, name in cands:
        if not np.all(np.isfinite(T0.t)) or not np.all(np.isfinite(T0.R)):
            continue
        if np.any(T0.apply(obj)[:, 2] >= 0):  # some sensor at or behind the station plane
            continue
        try:
            res = refine_pose(T0, P, m_local, local, sigma_rad, max_iterations=25)
        except (np.linalg.LinAlgError, ValueError):
            continue
        T = res.T_world_device
        if not np.all(np.isfinite(T.t)) or np.any(T.apply(P[np.unique(mine.sensor)])[:, 2] >= 0):
            continue
        away = 0
        if N is not None:
            seen = np.unique(mine.sensor)
            to_station = -T.apply(P[seen])  # station origin minus sensor, station frame
            n_st = N[seen] @ T.R.T
            away = int(np.sum(np.einsum("ij,ij->i", n_st, to_station) < 0))
        rms = float(np.sqrt(np.mean(res.residuals ** 2)))
        scored.append(PnPCandidate(T, rms, 2 * res.cost, away, name))
    if not scored:
        return InitResult(InitStatus.FAILED, None, sensors_used=ids,
                          message="no PnP candidate in front of the station survived refinement")
    # facing-away sensors weigh like 10-sigma outliers each
    scored.sort(key=lambda c: c.chi2 + 100.0 * c.facing_away)
    unique: list[PnPCandidate] = []
    for c in scored:
        if all(_distinct(c.T_station_device, u.T_station_device) for u in unique):
            unique.append(c)
    best = unique[0]
    status = InitStatus.OK
    msg = ""
    if len(unique) > 1:
        second = unique[1]
        d = (second.chi2 + 100.0 * second.facing_away) - (best.chi2 + 100.0 * best.facing_away)
        if d < 25.0:
            status = InitStatus.AMBIGUOUS
            msg = f"{len(unique)} distinct poses; runner-up worse by delta chi2 {d:.1f}"
    return InitResult(status, best.T_station_device, best.rms_rad, ids, tuple(unique), best.method, msg)
