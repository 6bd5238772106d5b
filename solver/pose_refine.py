"""Robust Levenberg-Marquardt refinement of one device pose against sweep angles of known stations.

This is the numerical core shared by :mod:`solver.pnp_init` (single-station refinement, with the
station at the identity) and :mod:`solver.pose_solver` (all stations).  It assumes clean input
(finite angles, sensor indices in range, every station calibrated and posed); the callers check.

* Residual ``r_i = wrap(predicted_i - measured_i)`` (rad), whitened by ``sigma_rad``.
* Huber loss with threshold ``huber_k`` (in sigmas), solved by iteratively reweighted LM.
* Update ``T_world_device <- T_world_device @ Transform.exp(xi)``, ``xi = [omega, v]``.
* Covariance of ``xi`` at the solution: ``sigma^2 (J^T W J)^-1`` (6x6, rotation block first), i.e.
  the right-perturbation (body-frame) tangent covariance as GTSAM's Pose3 marginals.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.measurements import AngleMeasurements, StationModel
from solver.reprojection import predict
from solver.se3 import Transform

ArrayF = npt.NDArray[np.float64]


def wrap_angle(a: npt.ArrayLike) -> ArrayF:
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class RefineResult:
    T_world_device: Transform
    covariance: ArrayF | None  # (6, 6) or None if J^T W J is singular
    residuals: ArrayF  # (M,) rad, predicted - measured
    weights: ArrayF  # (M,) final Huber weights in [0, 1]
    cost: float  # robust cost (sigma units)
    iterations: int
    converged: bool
    condition: float  # condition number of J^T W J


def residuals_and_jacobian(T_world_device: Transform, points_device: ArrayF, meas: AngleMeasurements,
                           stations: Mapping[int, StationModel], jacobian: bool = True,
                           ) -> tuple[ArrayF, ArrayF | None]:
    """Residuals (M,) rad and d r / d xi (M, 6) for the device right perturbation."""
    M = len(meas)
    r = np.empty(M)
    J = np.empty((M, 6)) if jacobian else None
    for key in np.unique(meas.station):
        idx = np.flatnonzero(meas.station == key)
        st = stations[int(key)]
        assert st.calibration is not None and st.T_world_station is not None
        pr = predict(points_device[meas.sensor[idx]], meas.axis[idx], T_world_device, st.T_world_station,
                     st.calibration, st.generation, jacobians=jacobian)
        r[idx] = wrap_angle(pr.angles - meas.angle[idx])
        if jacobian:
            assert J is not None and pr.J_device is not None
            J[idx] = pr.J_device
    return r, J


def _huber(e: ArrayF, k: float) -> tuple[ArrayF, float]:
    a = np.abs(e)
    w = np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))
    cost = float(np.sum(np.where(a <= k, 0.5 * e * e, k * a - 0.5 * k * k)))
    return w, cost


def refine_pose(T_world_device: Transform, points_device: npt.ArrayLike, meas: AngleMeasurements,
                stations: Mapping[int, StationModel], sigma_rad: float, huber_k: float = 3.0,
                max_iterations: int = 40, step_tol: float = 1e-10, chi2_tol: float = 1e-6) -> RefineResult:
    """Robust LM from ``T_world_device`` (see the module docstring); converged once a step's
    chi-square change (``dx' H dx``, sigma units) is below ``chi2_tol``."""
    P = np.asarray(points_device, float)
    T = T_world_device
    lam = 1e-3
    r, J = residuals_and_jacobian(T, P, meas, stations)
    w, cost = _huber(r / sigma_rad, huber_k)
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        assert J is not None
        Jw = J / sigma_rad
        H = (Jw * w[:, None]).T @ Jw
        g = (Jw * w[:, None]).T @ (r / sigma_rad)
        improved = False
        for _ in range(10):
            A = H + lam * np.diag(np.maximum(np.diag(H), 1e-12))
            try:
                dx = -np.linalg.solve(A, g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            T_new = T @ Transform.exp(dx)
            r_new, _ = residuals_and_jacobian(T_new, P, meas, stations, jacobian=False)
            w_new, cost_new = _huber(r_new / sigma_rad, huber_k)
            if np.isfinite(cost_new) and cost_new <= cost:
                improved = True
                break
            lam *= 10
        if not improved:
            converged = True  # no descent possible: at a minimum to numerical precision
            break
        rel = (cost - cost_new) / max(cost, 1e-30)
        T, cost = T_new, cost_new
        lam = max(lam / 10, 1e-9)
        r, J = residuals_and_jacobian(T, P, meas, stations)
        w, _ = _huber(r / sigma_rad, huber_k)
        # converged when the step is far below the noise: its chi^2 change is negligible
        if np.linalg.norm(dx) < step_tol or rel < 1e-14 or float(dx @ H @ dx) < chi2_tol:
            converged = True
            break
    assert J is not None
    Jw = J / sigma_rad
    H = (Jw * w[:, None]).T @ Jw
    try:
        cond = float(np.linalg.cond(H))
    except np.linalg.LinAlgError:
        cond = np.inf
    cov = None
    if np.isfinite(cond) and cond < 1e12:
        cov = np.linalg.inv(H)
        cov = 0.5 * (cov + cov.T)
    return RefineResult(T, cov, r, w, cost, it, converged, cond)
