"""One base station's pose re-solved from hits on sensors whose world positions are known.

When a station is bumped during tracking, the device keeps being tracked by the other stations (and
its IMU); the world positions of its sensors at each hit are then known, and the moved station's
new ``T_world_station`` is the only unknown: six parameters, fitted to that station's angles.  The
world stays the one the other stations define (nothing else is touched).

:func:`resolve_station` is robust Gauss-Newton / Levenberg-Marquardt on the analytic Jacobian of
:func:`solver.reprojection.predict` with respect to the station pose (right perturbation
``T_world_station <- T_world_station Exp([omega, v])``, rotation first), Huber-weighted per hit
(``huber_k`` sigmas), started from the station's old pose (a bump moves a station by centimetres
and a degree or two, well inside the basin).  Hits worse than ``outlier_sigmas`` at the solution
are dropped and the fit repeated once.

:func:`station_residuals` gives the residuals of one station's hits for known sensor positions
(the monitor's and the survey's consistency checks).

Units: metres, radians; points in the world frame; angles as the measurement model gives them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.calibration_model import LighthouseCalibration
from solver.pose_refine import wrap_angle
from solver.reprojection import predict
from solver.se3 import Transform, so3_exp

ArrayF = npt.NDArray[np.float64]


@dataclass(frozen=True)
class StationResolve:
    """Result of :func:`resolve_station`.  ``covariance`` is 6x6 over ``[omega (rad), v (m)]`` of the
    right perturbation (station frame), None when the fit is degenerate."""

    T_world_station: Transform | None
    rms_rad: float  # RMS of the inlier residuals at the solution
    hits_used: int
    hits: int
    covariance: ArrayF | None
    converged: bool
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.T_world_station is not None and self.converged

    def position_sigma_m(self) -> float:
        """1-sigma of the station position (largest axis), m; nan without a covariance."""
        if self.covariance is None:
            return float("nan")
        return float(np.sqrt(np.max(np.linalg.eigvalsh(self.covariance[3:, 3:]))))


def station_residuals(points_world: npt.ArrayLike, axis: npt.ArrayLike, angle: npt.ArrayLike,
                      T_world_station: Transform, calibration: LighthouseCalibration, generation: int) -> ArrayF:
    """Residuals (predicted - measured, rad, wrapped) of one station's hits on sensors at
    ``points_world`` (N, 3), metres."""
    P = np.asarray(points_world, float).reshape(-1, 3)
    if len(P) == 0:
        return np.zeros(0)
    pr = predict(P, np.asarray(axis, np.int64), Transform.identity(), T_world_station, calibration, generation)
    return wrap_angle(pr.angles - np.asarray(angle, float))


def _fit(P, axis, angle, T0, cal, gen, sigma, huber_k, max_iterations):
    T = T0
    lam = 1e-3
    ident = Transform.identity()

    def cost_of(Tc):
        r = wrap_angle(predict(P, axis, ident, Tc, cal, gen).angles - angle) / sigma
        a = np.abs(r)
        return float(np.sum(np.where(a <= huber_k, 0.5 * r * r, huber_k * (a - 0.5 * huber_k)))), r

    cost, _ = cost_of(T)
    converged = False
    H = None
    for _ in range(max_iterations):
        pr = predict(P, axis, ident, T, cal, gen, jacobians=True)
        r = wrap_angle(pr.angles - angle) / sigma
        a = np.abs(r)
        w = np.where(a <= huber_k, 1.0, huber_k / np.maximum(a, 1e-300))
        J = pr.J_station / sigma
        H = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r
        improved = False
        for _ in range(10):
            try:
                dx = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            Tn = T @ Transform(so3_exp(dx[:3]), dx[3:])
            cn, _ = cost_of(Tn)
            if cn <= cost:
                T, cost, improved = Tn, cn, True
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
        if not improved or (np.linalg.norm(dx[:3]) < 1e-9 and np.linalg.norm(dx[3:]) < 1e-8):
            converged = improved or lam < 1e6
            break
    else:
        converged = True
    return T, H, converged


def resolve_station(points_world: npt.ArrayLike, axis: npt.ArrayLike, angle: npt.ArrayLike,
                    T_init: Transform, calibration: LighthouseCalibration, generation: int,
                    sigma_rad: float = 1e-4, huber_k: float = 3.0, outlier_sigmas: float = 6.0,
                    max_iterations: int = 30, min_hits: int = 12) -> StationResolve:
    """``T_world_station`` of one station from its hits on sensors at known world positions.

    :param points_world: (N, 3) sensor positions at each hit's time, world frame, m.
    :param axis: (N,) 0/1; :param angle: (N,) measured angles, rad.
    :param T_init: the start (the station's pose before it moved).
    :return: a :class:`StationResolve`; bad input gives a message, never an exception.
    """
    P = np.asarray(points_world, float).reshape(-1, 3)
    ax = np.asarray(axis, np.int64).reshape(-1)
    ang = np.asarray(angle, float).reshape(-1)
    n = len(P)
    if not (len(ax) == len(ang) == n):
        return StationResolve(None, float("nan"), 0, n, None, False, "points, axis and angle differ in length")
    ok = np.all(np.isfinite(P), axis=1) & np.isfinite(ang) & ((ax == 0) | (ax == 1))
    P, ax, ang = P[ok], ax[ok], ang[ok]
    if len(P) < min_hits or len(np.unique(ax)) < 2:
        return StationResolve(None, float("nan"), 0, n, None, False,
                              f"{len(P)} usable hits (need {min_hits}, both axes)")
    T, H, conv = _fit(P, ax, ang, T_init, calibration, generation, sigma_rad, huber_k, max_iterations)
    r = station_residuals(P, ax, ang, T, calibration, generation)
    keep = np.abs(r) <= outlier_sigmas * sigma_rad
    if np.count_nonzero(keep) < len(r) and np.count_nonzero(keep) >= min_hits:
        T, H, conv = _fit(P[keep], ax[keep], ang[keep], T, calibration, generation, sigma_rad, huber_k,
                          max_iterations)
        r = station_residuals(P[keep], ax[keep], ang[keep], T, calibration, generation)
    else:
        keep = np.ones(len(r), bool)
    cov = None
    if H is not None:
        try:
            cov = np.linalg.inv(H)
            if not np.all(np.isfinite(cov)) or np.linalg.cond(H) > 1e14:
                cov = None
        except np.linalg.LinAlgError:
            cov = None
    rms = float(np.sqrt(np.mean(r * r))) if len(r) else float("nan")
    return StationResolve(T, rms, int(np.count_nonzero(keep)), n, cov, bool(conv),
                          "" if conv else "not converged")
