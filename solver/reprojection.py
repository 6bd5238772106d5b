"""Measurement function with poses: device sensors -> world -> station -> sweep angle, with Jacobians.

Chain (all positions in metres)::

    p_world   = T_world_device.apply(p_device)
    p_station = T_world_station.inverse().apply(p_world)
    angle     = model(p_station, calibration, axis)        # model_lh1 or model_lh2

Jacobians use the **right perturbation** of :mod:`solver.se3` with the tangent ``[omega, v]``
(rotation first, as GTSAM's Pose3): ``T_world_device <- T_world_device @ Transform.exp(xi)`` and
``T_world_station <- T_world_station @ Transform.exp(eta)``.  To first order::

    d p_station / d xi  = R_ws^T [ -R_wd [p_device]x ,  R_wd ]
    d p_station / d eta =        [  [p_station]x     ,  -I   ]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver import model_lh1, model_lh2
from solver.calibration_model import LighthouseCalibration
from solver.se3 import Transform, skew_many

ArrayF = npt.NDArray[np.float64]


def model_for(generation: int):  # -> module with angles / angles_and_jacobian
    """The reprojection model module of a lighthouse generation (1 or 2)."""
    if generation == 1:
        return model_lh1
    if generation == 2:
        return model_lh2
    raise ValueError(f"unknown lighthouse generation {generation!r} (expected 1 or 2)")


def station_angles(points_station: npt.ArrayLike, cal: LighthouseCalibration, generation: int,
                   axis: npt.ArrayLike) -> ArrayF:
    """Angles (N,) in rad of station-frame points (N, 3) for one station of the given generation."""
    return model_for(generation).angles(points_station, cal, axis)


def station_angles_and_jacobian(points_station: npt.ArrayLike, cal: LighthouseCalibration, generation: int,
                                axis: npt.ArrayLike) -> tuple[ArrayF, ArrayF]:
    """Angles (N,) and d angle / d p_station (N, 3)."""
    return model_for(generation).angles_and_jacobian(points_station, cal, axis)


@dataclass(frozen=True)
class Prediction:
    """Predicted angles for N sensor hits and, optionally, their Jacobians.

    ``angles`` (N,) rad; ``points_station`` (N, 3) m; ``J_point`` (N, 3) = d angle / d p_station;
    ``J_device`` (N, 6) and ``J_station`` (N, 6) with respect to right perturbations ``[omega, v]``
    of ``T_world_device`` and ``T_world_station``; ``J_point_device`` (N, 3) = d angle / d p_device.
    """

    angles: ArrayF
    points_station: ArrayF
    J_point: ArrayF | None = None
    J_device: ArrayF | None = None
    J_station: ArrayF | None = None
    J_point_device: ArrayF | None = None


def predict(points_device: npt.ArrayLike, axis: npt.ArrayLike, T_world_device: Transform,
            T_world_station: Transform, cal: LighthouseCalibration, generation: int,
            jacobians: bool = False) -> Prediction:
    """Predict the angles one station measures of sensor points given in the device frame.

    :param points_device: (N, 3) sensor positions in the device frame (m), one row per measurement.
    :param axis: int or (N,) axis per row (0/1).
    :param jacobians: also return the Jacobians (see :class:`Prediction`).
    """
    Pd = np.atleast_2d(np.asarray(points_device, dtype=float))
    Rwd, twd = T_world_device.R, T_world_device.t
    Rws, tws = T_world_station.R, T_world_station.t
    Pw = Pd @ Rwd.T + twd
    Ps = (Pw - tws) @ Rws  # R_ws^T (p_w - t_ws), row form
    model = model_for(generation)
    if not jacobians:
        return Prediction(model.angles(Ps, cal, axis), Ps)
    ang, Jp = model.angles_and_jacobian(Ps, cal, axis)
    # g = d angle / d p_world = R_ws Jp  (row vectors: Jp @ R_ws^T)
    g_world = Jp @ Rws.T
    # d angle / d xi_device: omega part = -g_world R_wd [p_d]x, v part = g_world R_wd
    g_dev = g_world @ Rwd  # (N, 3): d angle / d p_device
    J_dev = np.empty((Pd.shape[0], 6))
    J_dev[:, 3:] = g_dev
    J_dev[:, :3] = -np.einsum("ni,nij->nj", g_dev, skew_many(Pd))
    J_st = np.empty((Pd.shape[0], 6))
    J_st[:, :3] = np.einsum("ni,nij->nj", Jp, skew_many(Ps))
    J_st[:, 3:] = -Jp
    return Prediction(ang, Ps, Jp, J_dev, J_st, g_dev)
