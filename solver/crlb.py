"""Cramér-Rao lower bounds from the analytic Jacobians.

For independent Gaussian angle noise of standard deviation ``sigma_rad`` the Fisher information of
the device pose is ``F = J^T J / sigma^2`` with ``J`` the (M, 6) Jacobian of the predicted angles
with respect to the right perturbation ``[omega, v]`` of ``T_world_device``.  ``F^-1`` bounds the
covariance of any unbiased estimator of that tangent.  The scalar figures below are RMS bounds:
``sqrt(trace)`` of the rotation block (rad) and of the translation block (m; the trace does not
depend on whether the translation is expressed in body or world axes).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.measurements import AngleMeasurements, StationModel
from solver.pose_refine import residuals_and_jacobian
from solver.se3 import Transform

ArrayF = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PoseBound:
    covariance: ArrayF  # (6, 6), tangent [omega, v]
    orientation_rms_rad: float  # sqrt(trace of the rotation block)
    position_rms_m: float  # sqrt(trace of the translation block)

    @property
    def orientation_rms_deg(self) -> float:
        return float(np.degrees(self.orientation_rms_rad))


def device_fisher_information(meas: AngleMeasurements, points_device: npt.ArrayLike, T_world_device: Transform,
                              stations: Mapping[int, StationModel], sigma_rad: float) -> ArrayF:
    """6x6 Fisher information of the device pose for the sensor/axis/station pattern of ``meas``
    (the angle values themselves are not used)."""
    P = np.asarray(points_device, float)
    _, J = residuals_and_jacobian(T_world_device, P, meas, stations)
    assert J is not None
    return J.T @ J / sigma_rad ** 2


def device_pose_crlb(meas: AngleMeasurements, points_device: npt.ArrayLike, T_world_device: Transform,
                     stations: Mapping[int, StationModel], sigma_rad: float) -> PoseBound:
    """CRLB of the device pose with known stations (see the module docstring)."""
    F = device_fisher_information(meas, points_device, T_world_device, stations, sigma_rad)
    C = np.linalg.inv(F)
    return PoseBound(C, float(np.sqrt(np.trace(C[:3, :3]))), float(np.sqrt(np.trace(C[3:, 3:]))))


def bound_from_information(F: npt.ArrayLike) -> PoseBound:
    """PoseBound of a 6x6 information matrix (e.g. summed over several sweeps)."""
    C = np.linalg.inv(np.asarray(F, float))
    return PoseBound(C, float(np.sqrt(np.trace(C[:3, :3]))), float(np.sqrt(np.trace(C[3:, 3:]))))
