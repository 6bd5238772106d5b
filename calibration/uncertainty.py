"""Noise models and pose covariances for the least-squares calibrations.

Covariances are over the right perturbation ``T = T_hat Exp(xi)`` with ``xi = [omega (rad), v (m)]``
(``solver.se3``'s tangent order), i.e. expressed in the estimated frame itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solver.se3 import ArrayF

_SIGMA_FLOOR = 1e-10  # noise-free data: keep whitening finite


@dataclass(frozen=True)
class NoiseModel:
    """Isotropic per-axis standard deviations of a pose measurement (or pose residual)."""

    sigma_rotation_rad: float
    sigma_translation_m: float

    def __post_init__(self) -> None:
        for name in ("sigma_rotation_rad", "sigma_translation_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a positive number, got {v}")

    def whitening(self) -> ArrayF:
        """``(6,)`` factors that divide ``[omega, v]`` residuals into unit-variance ones."""
        return np.array([1.0 / self.sigma_rotation_rad] * 3 + [1.0 / self.sigma_translation_m] * 3)

    @staticmethod
    def from_residuals(residuals: ArrayF, n_params: int) -> NoiseModel:
        """Per-axis sigmas from ``(N, 6)`` ``[omega, v]`` residuals, giving ``n_params`` half to each part."""
        r = np.asarray(residuals, dtype=float).reshape(-1, 6)
        dof = max(3 * r.shape[0] - n_params / 2.0, 1.0)
        s_rot = math.sqrt(float(np.sum(r[:, :3] ** 2)) / dof)
        s_t = math.sqrt(float(np.sum(r[:, 3:] ** 2)) / dof)
        return NoiseModel(max(s_rot, _SIGMA_FLOOR), max(s_t, _SIGMA_FLOOR))


#: The robot-cell paper's per-stop tracker noise after averaging: an RMS position error of 0.3 mm and an
#: RMS rotation angle of 0.02 deg, i.e. 0.3/sqrt(3) mm and 0.02/sqrt(3) deg per axis.
PAPER_STOP_NOISE = NoiseModel(math.radians(0.02) / math.sqrt(3.0), 0.3e-3 / math.sqrt(3.0))


@dataclass(frozen=True)
class PoseCovariance:
    """6x6 covariance of ``[omega (rad), v (m)]`` of an estimated pose (right perturbation)."""

    covariance: ArrayF

    @property
    def sigma_rotation_rad(self) -> ArrayF:
        """1-sigma of the rotation about each axis of the estimated frame (radians)."""
        return np.sqrt(np.maximum(np.diag(self.covariance)[:3], 0.0))

    @property
    def sigma_translation_m(self) -> ArrayF:
        """1-sigma of the translation along each axis of the estimated frame (metres)."""
        return np.sqrt(np.maximum(np.diag(self.covariance)[3:], 0.0))

    def as_dict(self) -> dict[str, list[float]]:
        return {"sigma_rotation_rad": [float(v) for v in self.sigma_rotation_rad],
                "sigma_translation_m": [float(v) for v in self.sigma_translation_m]}


def gauss_newton_covariance(J_whitened: ArrayF) -> ArrayF:
    """``(J^T J)^-1`` for residuals already whitened by their measurement noise."""
    return np.linalg.pinv(J_whitened.T @ J_whitened)


def sandwich_covariance(JtJ: ArrayF, JtJb: ArrayF, measurement_var: ArrayF) -> ArrayF:
    """Covariance of a least-squares estimate whose residuals are correlated through shared measurements.

    First order: ``dx = -(J^T J)^-1 J^T J_b db``, so ``cov = H S_b H^T`` with ``H = (J^T J)^-1 J^T J_b``.
    ``J`` (m x p) and ``J_b`` (m x q) are derivatives of the same whitened residuals with respect to the
    parameters and to independent measurement perturbations of variances ``measurement_var`` (q,);
    this takes their products ``J^T J`` (p x p) and ``J^T J_b`` (p x q).
    """
    H = np.linalg.solve(JtJ, JtJb)
    return (H * np.asarray(measurement_var, dtype=float)) @ H.T
