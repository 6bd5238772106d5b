"""Angles -> geometry: sweep planes of single angles and rays of angle pairs, in the station frame.

Station frame: the lighthouse looks along -Z.  Directions returned are unit vectors with Z < 0.

Ideal (zero-calibration) geometry, with ``alpha = -angle`` conventions of the models:

* LH1 x sweep at angle ``x``: the plane ``X cos x - Z sin x = 0``  (normal ``(cos x, 0, -sin x)``);
  LH1 y sweep at ``y``: ``Y cos y + Z sin y = 0`` (normal ``(0, cos y, sin y)``).  With calibration,
  ``t = angle + phase`` replaces the angle and the tan-form tilt adds ``+tilt*Y`` (x) / ``-tilt*X`` (y).
* LH2 plane k at angle ``t``: ``X cos t - Z sin t + tan(Yd_k) Y = 0`` with ``Yd_k = tilt_k +- pi/6``
  (normal ``(cos t, tan Yd_k, -sin t)``).  An LH1 x sweep is the same plane with ``Yd = 0``.
* A pair ``(x, y)`` (LH1) gives the ray ``(-tan x, tan y, -1)``; a pair ``(t0, t1)`` (LH2) gives
  azimuth ``-(t0 + t1)/2`` and ``Y / sqrt(X^2 + Z^2) = sin((t1 - t0)/2) / tan(pi/6)``.

:func:`rays_from_angle_pairs` inverts the **full calibrated** model by Newton iterations started
from the ideal ray, so a ray is exact for every calibration term.

OpenCV camera frame for PnP: ``C = station rotated 180 deg about X`` (x right, y down, z forward):
``p_cam = R_CAM_STATION @ p_station``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from solver.calibration_model import LighthouseCalibration
from solver.reprojection import station_angles

ArrayF = npt.NDArray[np.float64]

#: Rotation taking station-frame coordinates to the OpenCV camera frame (x, -y, -z).
R_CAM_STATION = np.diag([1.0, -1.0, -1.0])

_TAN30 = np.tan(np.pi / 6)


def sweep_plane_normals(angles: npt.ArrayLike, axis: npt.ArrayLike, generation: int,
                        cal: LighthouseCalibration | None = None) -> ArrayF:
    """Unit normals (N, 3), station frame, of the planes swept at ``angles`` (rad) on ``axis``.

    With ``cal`` the phase and tilt terms are applied (they keep the sweep a plane); curve, gib and
    ogee bend the sweep and are ignored here (use :func:`rays_from_angle_pairs` for exact rays).
    """
    a = np.asarray(angles, float).reshape(-1)
    ax = np.broadcast_to(np.asarray(axis, np.intp), a.shape)
    phase = cal.phase[ax] if cal is not None else 0.0
    tilt = cal.tilt[ax] if cal is not None else np.zeros(a.shape)
    t = a + phase
    n = np.empty((a.size, 3))
    if generation == 1:
        # x sweep: X cos t - Z sin t + tilt*Y = 0;  y sweep: Y cos t + Z sin t - tilt*X = 0
        # (tilt in tan form; exact for phase and tilt)
        is_y = ax == 1
        c, s = np.cos(t), np.sin(t)
        n[:, 0] = np.where(is_y, -tilt, c)
        n[:, 1] = np.where(is_y, c, tilt)
        n[:, 2] = np.where(is_y, s, -s)
    elif generation == 2:
        sgn = np.where(ax == 1, -1.0, 1.0)
        tan_yd = np.tan(tilt + sgn * np.pi / 6)
        n[:, 0] = np.cos(t)
        n[:, 1] = tan_yd
        n[:, 2] = -np.sin(t)
    else:
        raise ValueError(f"unknown generation {generation!r}")
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def ideal_rays(angle_pairs: npt.ArrayLike, generation: int) -> ArrayF:
    """Unit directions (N, 3), station frame, of angle pairs (N, 2) under the zero-calibration model."""
    A = np.atleast_2d(np.asarray(angle_pairs, float))
    if generation == 1:
        d = np.column_stack([-np.tan(A[:, 0]), np.tan(A[:, 1]), -np.ones(len(A))])
    elif generation == 2:
        az = -(A[:, 0] + A[:, 1]) / 2
        h = np.sin((A[:, 1] - A[:, 0]) / 2) / _TAN30
        d = np.column_stack([np.sin(az), h, -np.cos(az)])
    else:
        raise ValueError(f"unknown generation {generation!r}")
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _model_pairs(dirs: ArrayF, cal: LighthouseCalibration, generation: int) -> ArrayF:
    n = len(dirs)
    both = station_angles(np.concatenate([dirs, dirs]), cal, generation, np.repeat([0, 1], n))
    return np.column_stack([both[:n], both[n:]])


def rays_from_angle_pairs(angle_pairs: npt.ArrayLike, cal: LighthouseCalibration, generation: int,
                          max_iterations: int = 12, tol: float = 1e-13) -> tuple[ArrayF, npt.NDArray[np.bool_]]:
    """Exact rays of angle pairs under the calibrated model.

    :param angle_pairs: (N, 2) measured angles (rad), column 0 = axis 0, column 1 = axis 1.
    :return: (unit directions (N, 3) in the station frame, converged mask (N,)).  Rows whose input is
        not finite or where the iteration did not converge are flagged False (their ray is NaN).
    """
    A = np.atleast_2d(np.asarray(angle_pairs, float))
    finite = np.all(np.isfinite(A), axis=1)
    u = np.where(finite[:, None], A, 0.0).copy()  # "ideal angles" parametrising the ray
    ok = np.zeros(len(A), bool)
    h = 1e-7
    for _ in range(max_iterations):
        d = ideal_rays(u, generation)
        r = _model_pairs(d, cal, generation) - A
        err = np.max(np.abs(np.where(finite[:, None], r, 0.0)), axis=1)
        ok = finite & (err < tol)
        if np.all(ok | ~finite):
            break
        # numeric 2x2 Jacobian d model / d u, vectorised
        J = np.empty((len(A), 2, 2))
        for k in range(2):
            du = np.zeros(2)
            du[k] = h
            J[:, :, k] = (_model_pairs(ideal_rays(u + du, generation), cal, generation)
                          - _model_pairs(ideal_rays(u - du, generation), cal, generation)) / (2 * h)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        good = np.abs(det) > 1e-9
        inv = np.empty_like(J)
        inv[:, 0, 0], inv[:, 1, 1] = J[:, 1, 1], J[:, 0, 0]
        inv[:, 0, 1], inv[:, 1, 0] = -J[:, 0, 1], -J[:, 1, 0]
        inv /= np.where(good, det, 1.0)[:, None, None]
        step = np.einsum("nij,nj->ni", inv, np.where(finite[:, None], r, 0.0))
        u = u - np.where(good[:, None], step, r)
    d = ideal_rays(u, generation)
    r = _model_pairs(d, cal, generation) - A
    ok = finite & np.all(np.abs(np.where(finite[:, None], r, np.inf)) < 1e-9, axis=1)
    d[~ok] = np.nan
    return d, ok


def image_points_from_rays(dirs_station: npt.ArrayLike) -> ArrayF:
    """Normalised OpenCV image points (N, 2) ``(x_c/z_c, y_c/z_c)`` of station-frame directions."""
    D = np.atleast_2d(np.asarray(dirs_station, float)) @ R_CAM_STATION.T
    return D[:, :2] / D[:, 2:3]
