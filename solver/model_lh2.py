"""Lighthouse 2 (gen 2) measurement model: a point in a station's frame -> its sweep-plane angle.

Frames and units
    ``points_station`` are metres in the **station frame** (the lighthouse looks along its -Z axis).
    Angles are radians.

Axes
    axis 0 = plane 0 (slanted by +30 deg plus ``tilt[0]``), axis 1 = plane 1 (-30 deg plus
    ``tilt[1]``).  The *plane angle* returned here is what libsurvive reports for a ``B`` line:
    the rotor angle ``A = 2*pi*dt/period`` minus ``2*pi/3`` (plane 0) or ``4*pi/3`` (plane 1), see
    :func:`rotor_angle_from_plane_angle`.  With zero calibration, a point straight ahead gives 0 on
    both planes and ``(0, 1, -1) -> (-0.615480, +0.615480)``; in general
    ``angle_k = -atan2(X, -Z) - asin(tan(+-pi/6) * Y / sqrt(X^2 + Z^2))``.

Calibration (libsurvive ``survive_reproject_axis_gen2``), with ``Z' = -Z`` and ``sgn = +1`` for
axis 0, ``-1`` for axis 1::

    B   = atan2(Z', X)
    Yd  = tilt + sgn*pi/6                    # tilt is the raw OOTX value (radians)
    q   = clamp(tan(Yd) * Y / sqrt(X^2 + Z'^2))
    sp  = ogeemag * sin(B - asin(q) + ogeephase)
    s   = asin(clamp(Y / (|P| * cos(Yd))))
    m   = f0 s^5 + f1 s^4 + f2 s^3 + f3 s^2,   acc = dm/ds
    c   = sp + curve
    q2  = clamp(q + m*c / (cos(Yd) - acc*c*sin(Yd)))
    angle = B - asin(q2) + gibmag*sin(B - asin(q2) + gibphase) - phase - pi/2

with ``f = [-8.0108022e-6, 0.0028679863, 5.3685255e-6, 0.0076069798]`` (``calc_cal_series``).

Vectorised over N points; ``axis`` may be one int or an (N,) int array.  The Jacobian is analytic
and exact except where an ``asin`` argument is clamped (there it is 0).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from solver.calibration_model import LighthouseCalibration

ArrayF = npt.NDArray[np.float64]

GENERATION = 2

#: Coefficients of libsurvive's ``calc_cal_series`` polynomial (curve/ogee correction).
CAL_SERIES = (-8.0108022e-06, 0.0028679863, 5.3685255000000001e-06, 0.0076069798000000001)

#: Nominal slant of the two sweep planes (rad): plane 0 at +pi/6, plane 1 at -pi/6.
PLANE_SLANT = np.pi / 6


def rotor_angle_from_plane_angle(angle: npt.ArrayLike, axis: npt.ArrayLike) -> ArrayF:
    """Rotor angle ``A = 2*pi*dt/period`` (rad) at which plane ``axis`` produces ``angle``.

    ``A = angle + 2*pi/3`` for plane 0 and ``angle + 4*pi/3`` for plane 1 (so a target straight
    ahead is hit at 120 deg and 240 deg).  libsurvive's ``check_generated`` vector 2.024090911 is this
    quantity for plane 0.
    """
    return np.asarray(angle, dtype=float) + 2.0 * np.pi * (np.asarray(axis) + 1.0) / 3.0


def plane_angle_from_rotor_angle(rotor_angle: npt.ArrayLike, axis: npt.ArrayLike) -> ArrayF:
    """Inverse of :func:`rotor_angle_from_plane_angle`."""
    return np.asarray(rotor_angle, dtype=float) - 2.0 * np.pi * (np.asarray(axis) + 1.0) / 3.0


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


def _dasin(x_raw: ArrayF, x: ArrayF) -> ArrayF:
    inside = np.abs(x_raw) < 1.0
    return np.where(inside, 1.0 / np.sqrt(np.maximum(1.0 - x * x, 1e-300)), 0.0)


def _evaluate(points_station: npt.ArrayLike, cal: LighthouseCalibration, axis: npt.ArrayLike,
              want_jacobian: bool) -> tuple[ArrayF, ArrayF | None]:
    P, ax = _prepare(points_station, axis)
    X, Y, Zp = P[:, 0], P[:, 1], -P[:, 2]
    sgn = np.where(ax == 1, -1.0, 1.0)
    phase, tilt, curve = cal.phase[ax], cal.tilt[ax], cal.curve[ax]
    gibpha, gibmag = cal.gibphase[ax], cal.gibmag[ax]
    ogeepha, ogeemag = cal.ogeephase[ax], cal.ogeemag[ax]
    f0, f1, f2, f3 = CAL_SERIES

    B = np.arctan2(Zp, X)
    Yd = tilt + sgn * PLANE_SLANT
    tA, cY, sY = np.tan(Yd), np.cos(Yd), np.sin(Yd)
    rho2 = X * X + Zp * Zp
    rho = np.sqrt(rho2)
    safe_rho = np.where(rho > 0, rho, 1.0)
    q_raw = np.where(rho > 0, tA * Y / safe_rho, 0.0)
    q = np.clip(q_raw, -1.0, 1.0)
    asq = np.arcsin(q)
    og_arg = B - asq + ogeepha
    sp = ogeemag * np.sin(og_arg)
    r2 = rho2 + Y * Y
    r = np.sqrt(r2)
    safe_r = np.where(r > 0, r, 1.0)
    w_raw = np.where(r > 0, Y / safe_r / cY, 0.0)
    w = np.clip(w_raw, -1.0, 1.0)
    s = np.arcsin(w)
    mod = ((((f0 * s + f1) * s + f2) * s + f3) * s) * s
    acc = (((5 * f0 * s + 4 * f1) * s + 3 * f2) * s + 2 * f3) * s
    c = sp + curve
    den = cY - acc * c * sY
    q2_raw = q + mod * c / den
    q2 = np.clip(q2_raw, -1.0, 1.0)
    as2 = np.arcsin(q2)
    g = B - as2
    gib_arg = g + gibpha
    angle = g + gibmag * np.sin(gib_arg) - phase - np.pi / 2
    if not want_jacobian:
        return angle, None

    # Gradients as (N, 3) arrays over (X, Y, Z').
    zeros = np.zeros_like(X)
    inv_rho2 = np.where(rho2 > 0, 1.0 / np.where(rho2 > 0, rho2, 1.0), 0.0)
    dB = np.stack([-Zp * inv_rho2, zeros, X * inv_rho2], axis=1)
    inv_rho3 = inv_rho2 / safe_rho
    dq = np.stack([-tA * Y * X * inv_rho3, np.where(rho > 0, tA / safe_rho, 0.0), -tA * Y * Zp * inv_rho3], axis=1)
    dq *= (np.abs(q_raw) < 1.0)[:, None]
    dasq = _dasin(q_raw, q)[:, None] * dq
    dsp = (ogeemag * np.cos(og_arg))[:, None] * (dB - dasq)
    inv_r3 = np.where(r > 0, 1.0 / safe_r ** 3, 0.0)
    dw = np.stack([-Y * X * inv_r3, np.where(r > 0, 1.0 / safe_r, 0.0) - Y * Y * inv_r3, -Y * Zp * inv_r3], axis=1)
    dw /= cY[:, None]
    ds = _dasin(w_raw, w)[:, None] * dw
    dacc_ds = ((20 * f0 * s + 12 * f1) * s + 6 * f2) * s + 2 * f3
    dmod = acc[:, None] * ds
    dacc = dacc_ds[:, None] * ds
    dc = dsp
    dden = -sY[:, None] * (dacc * c[:, None] + acc[:, None] * dc)
    num = mod * c
    dnum = dmod * c[:, None] + mod[:, None] * dc
    dq2 = dq + (dnum * den[:, None] - num[:, None] * dden) / (den * den)[:, None]
    dq2 *= (np.abs(q2_raw) < 1.0)[:, None]
    das2 = _dasin(q2_raw, q2)[:, None] * dq2
    dg = dB - das2
    dangle = (1.0 + gibmag * np.cos(gib_arg))[:, None] * dg
    dangle[:, 2] *= -1.0  # Z' = -Z
    return angle, dangle


def angles(points_station: npt.ArrayLike, cal: LighthouseCalibration, axis: npt.ArrayLike) -> ArrayF:
    """Plane angles (rad), shape (N,), of points (N, 3) in the station frame, for plane ``axis``."""
    return _evaluate(points_station, cal, axis, False)[0]


def angles_and_jacobian(points_station: npt.ArrayLike, cal: LighthouseCalibration,
                        axis: npt.ArrayLike) -> tuple[ArrayF, ArrayF]:
    """Angles (N,) and their derivative with respect to the station-frame point, (N, 3) in rad/m."""
    ang, J = _evaluate(points_station, cal, axis, True)
    assert J is not None
    return ang, J


def angles_xy(points_station: npt.ArrayLike, cal: LighthouseCalibration) -> ArrayF:
    """Both planes at once: (N, 2) with column 0 = plane 0, column 1 = plane 1."""
    P = np.atleast_2d(np.asarray(points_station, dtype=float))
    n = P.shape[0]
    both = angles(np.concatenate([P, P]), cal, np.repeat([0, 1], n))
    return np.stack([both[:n], both[n:]], axis=1)
