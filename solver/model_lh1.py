"""Lighthouse 1 (gen 1) measurement model: a point in a station's frame -> the sweep angle it sees.

Frames and units
    ``points_station`` are metres in the **station frame** (the lighthouse looks along its own
    -Z axis, +Y up on the station face, +X completing a right-handed frame).  Angles are radians.

Axes
    axis 0 = the x (horizontal) sweep, axis 1 = the y (vertical) sweep.  With zero calibration
    ``x = -atan2(X, -Z)`` and ``y = atan2(Y, -Z)``, so ``(1, 0, -1) -> x = -pi/4``; 0 is straight
    ahead.  These are the angles libsurvive's gen-1 pipeline reports (timeinsweep*pi/400000 - pi/2).

Calibration (libsurvive ``survive_reproject_axis``)
    With ``Z' = -Z`` and, for axis 0, ``(a, o, s) = (X, Y, +1)``; for axis 1, ``(Y, X, -1)``::

        t  = pi/2 - s*atan2(a, Z')
        t -= phase
        t -= asin(clamp(tilt * o / sqrt(a^2 + Z'^2)))      # tilt in tan form: tan(OOTX tilt)
        t -= gibmag * cos(gibphase + t)
        t += curve * atan2(o, Z')^2
        angle = t - pi/2

    ``tilt`` is the **tan form** (``tan`` of the OOTX half-float), as libsurvive keeps it and as its
    ``.json`` stores ``fcaltilt``; ``ogeephase``/``ogeemag`` are unused by LH1.

All functions are vectorised over N points; ``axis`` may be one int or an (N,) int array.
The Jacobian is exact (analytic) except where an ``asin`` argument is clamped, where it is 0.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from solver.calibration_model import LighthouseCalibration

ArrayF = npt.NDArray[np.float64]

GENERATION = 1


def _prepare(points_station: npt.ArrayLike, axis: npt.ArrayLike) -> tuple[ArrayF, np.ndarray]:
    P = np.asarray(points_station, dtype=float)
    if P.ndim == 1:
        P = P[None, :]
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points_station must be (N, 3), got {P.shape}")
    ax = np.broadcast_to(np.asarray(axis, dtype=np.intp), (P.shape[0],))
    if np.any((ax != 0) & (ax != 1)):
        raise ValueError("axis must be 0 or 1")
    return P, ax


def _evaluate(points_station: npt.ArrayLike, cal: LighthouseCalibration, axis: npt.ArrayLike,
              want_jacobian: bool) -> tuple[ArrayF, ArrayF | None]:
    P, ax = _prepare(points_station, axis)
    X, Y, Zp = P[:, 0], P[:, 1], -P[:, 2]
    is_y = ax == 1
    a = np.where(is_y, Y, X)
    o = np.where(is_y, X, Y)
    s = np.where(is_y, -1.0, 1.0)
    phase, tilt, curve = cal.phase[ax], cal.tilt[ax], cal.curve[ax]
    gibpha, gibmag = cal.gibphase[ax], cal.gibmag[ax]

    r2_a = a * a + Zp * Zp
    m = np.sqrt(r2_a)
    t = np.pi / 2 - s * np.arctan2(a, Zp)
    t = t - phase
    with np.errstate(divide="ignore", invalid="ignore"):
        u_raw = tilt * o / m
    u_raw = np.where(m > 0, u_raw, 0.0)
    u = np.clip(u_raw, -1.0, 1.0)
    t = t - np.arcsin(u)
    gib_arg = gibpha + t
    t3 = t - gibmag * np.cos(gib_arg)
    c = np.arctan2(o, Zp)
    angle = t3 + curve * c * c - np.pi / 2
    if not want_jacobian:
        return angle, None

    # Derivatives with respect to (a, o, Z').
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_r2a = np.where(r2_a > 0, 1.0 / r2_a, 0.0)
        datan_da, datan_dz = Zp * inv_r2a, -a * inv_r2a
        inside = np.abs(u_raw) < 1.0
        dasin = np.where(inside, 1.0 / np.sqrt(np.maximum(1.0 - u * u, 1e-300)), 0.0)
        m3 = np.where(m > 0, m ** 3, np.inf)
        du_da = -tilt * o * a / m3
        du_do = np.where(m > 0, tilt / np.where(m > 0, m, 1.0), 0.0)
        du_dz = -tilt * o * Zp / m3
    # t (after tilt) = pi/2 - s*atan2(a, Z') - phase - asin(u)
    dt_da = -s * datan_da - dasin * du_da
    dt_do = -dasin * du_do
    dt_dz = -s * datan_dz - dasin * du_dz
    gib = 1.0 + gibmag * np.sin(gib_arg)
    r2_o = o * o + Zp * Zp
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_r2o = np.where(r2_o > 0, 1.0 / r2_o, 0.0)
    dc_do, dc_dz = Zp * inv_r2o, -o * inv_r2o
    k = 2.0 * curve * c
    dA_da = gib * dt_da
    dA_do = gib * dt_do + k * dc_do
    dA_dz = gib * dt_dz + k * dc_dz
    J = np.empty((P.shape[0], 3))
    J[:, 0] = np.where(is_y, dA_do, dA_da)
    J[:, 1] = np.where(is_y, dA_da, dA_do)
    J[:, 2] = -dA_dz  # Z' = -Z
    return angle, J


def angles(points_station: npt.ArrayLike, cal: LighthouseCalibration, axis: npt.ArrayLike) -> ArrayF:
    """Sweep angles (rad), shape (N,), of points (N, 3) in the station frame, for ``axis`` (0 or 1)."""
    return _evaluate(points_station, cal, axis, False)[0]


def angles_and_jacobian(points_station: npt.ArrayLike, cal: LighthouseCalibration,
                        axis: npt.ArrayLike) -> tuple[ArrayF, ArrayF]:
    """Angles (N,) and their derivative with respect to the station-frame point, (N, 3) in rad/m."""
    ang, J = _evaluate(points_station, cal, axis, True)
    assert J is not None
    return ang, J


def angles_xy(points_station: npt.ArrayLike, cal: LighthouseCalibration) -> ArrayF:
    """Both axes at once: (N, 2) with column 0 = x sweep, column 1 = y sweep."""
    P = np.atleast_2d(np.asarray(points_station, dtype=float))
    n = P.shape[0]
    both = angles(np.concatenate([P, P]), cal, np.repeat([0, 1], n))
    return np.stack([both[:n], both[n:]], axis=1)
