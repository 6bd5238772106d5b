"""Compiled (numba) lighthouse measurement models: the only implementation of the LH1 and LH2 rules.

The math (libsurvive's ``survive_reproject_axis`` / ``survive_reproject_axis_gen2`` with every
calibration term, the clamping of the ``asin`` arguments and the guards at ``rho = 0`` / ``r = 0``)
is documented in :mod:`solver.model_lh1` and :mod:`solver.model_lh2`; their vectorised public
functions (``angles``, ``angles_and_jacobian``, ``angles_xy``) validate their input in Python and
call :func:`angles_batch`.  Compiled code (e.g. a factor-graph kernel evaluating one light hit at
a time) calls :func:`lh1_angle_grad` / :func:`lh2_angle_grad` / :func:`angle_grad` directly.

Frames and units
    ``(X, Y, Z)`` is a point in the **station frame**, metres (the lighthouse looks along its -Z
    axis, +Y up on the station face).  Angles are radians, gradients are rad/m with respect to
    ``(X, Y, Z)`` in that frame.

Arguments
    ``axis`` int64, 0 or 1 (LH1: x / y sweep; LH2: plane 0 / plane 1).  ``cal`` float64 ``(7, 2)``
    in :meth:`solver.calibration_model.LighthouseCalibration.stacked` order: rows ``phase, tilt,
    curve, gibphase, gibmag, ogeephase, ogeemag`` (tilt in model form: LH1 ``tan`` of the OOTX
    angle, LH2 the OOTX angle), columns = axis.  ``generation`` int64, 1 or 2.

The scalar functions return ``(angle, dX, dY, dZ)`` and allocate nothing.  The gradient is exact
(analytic) except where an ``asin`` argument is clamped to [-1, 1], where its contribution is 0.
The expressions follow the order of the former numpy code term by term (no fused multiply-add:
numba does not contract without ``fastmath``), so the only differences from it come from the
math library (numpy's SIMD ``atan2``/``asin``/``sin``/``cos``/``tan``/``pow`` versus libm).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

#: Row of each calibration term in ``cal`` (``LighthouseCalibration.stacked()`` order).
PHASE, TILT, CURVE, GIBPHASE, GIBMAG, OGEEPHASE, OGEEMAG = 0, 1, 2, 3, 4, 5, 6

#: Coefficients of libsurvive's ``calc_cal_series`` polynomial (LH2 curve/ogee correction).
CAL_SERIES = (-8.0108022e-06, 0.0028679863, 5.3685255000000001e-06, 0.0076069798000000001)
F0, F1, F2, F3 = CAL_SERIES

#: Nominal slant of the two LH2 sweep planes (rad): plane 0 at +pi/6, plane 1 at -pi/6.
PLANE_SLANT = math.pi / 6

HALF_PI = math.pi / 2
INF = math.inf


@njit(cache=True, nogil=True)
def _clamp1(x: float) -> float:
    """``x`` clamped to [-1, 1]; NaN stays NaN (as ``np.clip``)."""
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


@njit(cache=True, nogil=True)
def _dasin(x_raw: float, x: float) -> float:
    """d asin(x)/dx, 0 where the argument ``x_raw`` was clamped (``|x_raw| >= 1``) or NaN."""
    if abs(x_raw) < 1.0:
        v = 1.0 - x * x
        if v < 1e-300:
            v = 1e-300
        return 1.0 / math.sqrt(v)
    return 0.0


@njit(cache=True, nogil=True)
def lh1_angle_grad(X: float, Y: float, Z: float, axis: int, cal: np.ndarray) -> tuple[float, float, float, float]:
    """LH1 sweep angle (rad) of station-frame point ``(X, Y, Z)`` (m) on ``axis`` and its gradient
    ``(dX, dY, dZ)`` (rad/m).  Math: :mod:`solver.model_lh1`."""
    Zp = -Z
    if axis == 1:
        a, o, s = Y, X, -1.0
    else:
        a, o, s = X, Y, 1.0
    phase = cal[PHASE, axis]
    tilt = cal[TILT, axis]
    curve = cal[CURVE, axis]
    gibpha = cal[GIBPHASE, axis]
    gibmag = cal[GIBMAG, axis]

    r2_a = a * a + Zp * Zp
    m = math.sqrt(r2_a)
    t = HALF_PI - s * math.atan2(a, Zp)
    t = t - phase
    u_raw = tilt * o / m if m > 0 else 0.0
    u = _clamp1(u_raw)
    t = t - math.asin(u)
    gib_arg = gibpha + t
    t3 = t - gibmag * math.cos(gib_arg)
    c = math.atan2(o, Zp)
    angle = t3 + curve * c * c - HALF_PI

    # Derivatives with respect to (a, o, Z').
    inv_r2a = 1.0 / r2_a if r2_a > 0 else 0.0
    datan_da = Zp * inv_r2a
    datan_dz = -a * inv_r2a
    dasin = _dasin(u_raw, u)
    m3 = m ** 3.0 if m > 0 else INF
    du_da = -tilt * o * a / m3
    du_do = tilt / m if m > 0 else 0.0
    du_dz = -tilt * o * Zp / m3
    # t (after tilt) = pi/2 - s*atan2(a, Z') - phase - asin(u)
    dt_da = -s * datan_da - dasin * du_da
    dt_do = -dasin * du_do
    dt_dz = -s * datan_dz - dasin * du_dz
    gib = 1.0 + gibmag * math.sin(gib_arg)
    r2_o = o * o + Zp * Zp
    inv_r2o = 1.0 / r2_o if r2_o > 0 else 0.0
    dc_do = Zp * inv_r2o
    dc_dz = -o * inv_r2o
    k = 2.0 * curve * c
    dA_da = gib * dt_da
    dA_do = gib * dt_do + k * dc_do
    dA_dz = gib * dt_dz + k * dc_dz
    if axis == 1:
        return angle, dA_do, dA_da, -dA_dz  # Z' = -Z
    return angle, dA_da, dA_do, -dA_dz


@njit(cache=True, nogil=True)
def lh2_angle_grad(X: float, Y: float, Z: float, axis: int, cal: np.ndarray) -> tuple[float, float, float, float]:
    """LH2 plane angle (rad) of station-frame point ``(X, Y, Z)`` (m) on plane ``axis`` and its
    gradient ``(dX, dY, dZ)`` (rad/m).  Math: :mod:`solver.model_lh2`."""
    Zp = -Z
    sgn = -1.0 if axis == 1 else 1.0
    phase = cal[PHASE, axis]
    tilt = cal[TILT, axis]
    curve = cal[CURVE, axis]
    gibpha = cal[GIBPHASE, axis]
    gibmag = cal[GIBMAG, axis]
    ogeepha = cal[OGEEPHASE, axis]
    ogeemag = cal[OGEEMAG, axis]

    B = math.atan2(Zp, X)
    Yd = tilt + sgn * PLANE_SLANT
    tA = math.tan(Yd)
    cY = math.cos(Yd)
    sY = math.sin(Yd)
    rho2 = X * X + Zp * Zp
    rho = math.sqrt(rho2)
    safe_rho = rho if rho > 0 else 1.0
    q_raw = tA * Y / safe_rho if rho > 0 else 0.0
    q = _clamp1(q_raw)
    asq = math.asin(q)
    og_arg = B - asq + ogeepha
    sp = ogeemag * math.sin(og_arg)
    r2 = rho2 + Y * Y
    r = math.sqrt(r2)
    safe_r = r if r > 0 else 1.0
    w_raw = Y / safe_r / cY if r > 0 else 0.0
    w = _clamp1(w_raw)
    s = math.asin(w)
    mod = ((((F0 * s + F1) * s + F2) * s + F3) * s) * s
    acc = (((5.0 * F0 * s + 4.0 * F1) * s + 3.0 * F2) * s + 2.0 * F3) * s
    c = sp + curve
    den = cY - acc * c * sY
    q2_raw = q + mod * c / den
    q2 = _clamp1(q2_raw)
    as2 = math.asin(q2)
    g = B - as2
    gib_arg = g + gibpha
    angle = g + gibmag * math.sin(gib_arg) - phase - HALF_PI

    # Gradients over (X, Y, Z'), one scalar per component.
    inv_rho2 = 1.0 / rho2 if rho2 > 0 else 0.0
    dB_x = -Zp * inv_rho2
    dB_z = X * inv_rho2  # dB_y = 0
    inv_rho3 = inv_rho2 / safe_rho
    dq_ok = 1.0 if abs(q_raw) < 1.0 else 0.0
    dq_x = -tA * Y * X * inv_rho3 * dq_ok
    dq_y = (tA / safe_rho if rho > 0 else 0.0) * dq_ok
    dq_z = -tA * Y * Zp * inv_rho3 * dq_ok
    dasq_f = _dasin(q_raw, q)
    dasq_x = dasq_f * dq_x
    dasq_y = dasq_f * dq_y
    dasq_z = dasq_f * dq_z
    oc = ogeemag * math.cos(og_arg)
    dsp_x = oc * (dB_x - dasq_x)
    dsp_y = oc * (0.0 - dasq_y)
    dsp_z = oc * (dB_z - dasq_z)
    inv_r3 = 1.0 / safe_r ** 3.0 if r > 0 else 0.0
    inv_r = 1.0 / safe_r if r > 0 else 0.0
    dw_x = -Y * X * inv_r3 / cY
    dw_y = (inv_r - Y * Y * inv_r3) / cY
    dw_z = -Y * Zp * inv_r3 / cY
    ds_f = _dasin(w_raw, w)
    ds_x = ds_f * dw_x
    ds_y = ds_f * dw_y
    ds_z = ds_f * dw_z
    dacc_ds = ((20.0 * F0 * s + 12.0 * F1) * s + 6.0 * F2) * s + 2.0 * F3
    msY = -sY
    num = mod * c
    dd = den * den
    dq2_ok = 1.0 if abs(q2_raw) < 1.0 else 0.0
    das2_f = _dasin(q2_raw, q2)
    gfac = 1.0 + gibmag * math.cos(gib_arg)
    # per component: dmod = acc*ds, dacc = dacc_ds*ds, dc = dsp,
    # dden = -sY*(dacc*c + acc*dc), dnum = dmod*c + mod*dc, dq2 = dq + (dnum*den - num*dden)/den^2
    dden = msY * (dacc_ds * ds_x * c + acc * dsp_x)
    dnum = acc * ds_x * c + mod * dsp_x
    dq2_x = (dq_x + (dnum * den - num * dden) / dd) * dq2_ok
    dden = msY * (dacc_ds * ds_y * c + acc * dsp_y)
    dnum = acc * ds_y * c + mod * dsp_y
    dq2_y = (dq_y + (dnum * den - num * dden) / dd) * dq2_ok
    dden = msY * (dacc_ds * ds_z * c + acc * dsp_z)
    dnum = acc * ds_z * c + mod * dsp_z
    dq2_z = (dq_z + (dnum * den - num * dden) / dd) * dq2_ok
    dX = gfac * (dB_x - das2_f * dq2_x)
    dY = gfac * (0.0 - das2_f * dq2_y)
    dZ = gfac * (dB_z - das2_f * dq2_z)
    return angle, dX, dY, -dZ  # Z' = -Z


@njit(cache=True, nogil=True)
def angle_grad(X: float, Y: float, Z: float, axis: int, cal: np.ndarray,
               generation: int) -> tuple[float, float, float, float]:
    """:func:`lh1_angle_grad` (``generation`` 1) or :func:`lh2_angle_grad` (2)."""
    if generation == 1:
        return lh1_angle_grad(X, Y, Z, axis, cal)
    if generation == 2:
        return lh2_angle_grad(X, Y, Z, axis, cal)
    raise ValueError("generation must be 1 or 2")


@njit(cache=True, nogil=True)
def angles_batch(P: np.ndarray, axis: np.ndarray, cal: np.ndarray, generation: int,
                 want_jacobian: bool) -> tuple[np.ndarray, np.ndarray]:
    """Angles ``(N,)`` (rad) and gradients ``J (N, 3)`` (rad/m; zeros unless ``want_jacobian``) of
    the station-frame points ``P (N, 3)`` (m), ``axis (N,)`` int64 per row."""
    n = P.shape[0]
    ang = np.empty(n)
    J = np.zeros((n, 3))
    for i in range(n):
        a, dx, dy, dz = angle_grad(P[i, 0], P[i, 1], P[i, 2], axis[i], cal, generation)
        ang[i] = a
        if want_jacobian:
            J[i, 0] = dx
            J[i, 1] = dy
            J[i, 2] = dz
    return ang, J


# -- the Python entry of both models (solver.model_lh1 / solver.model_lh2 call these) ------------
def _prepare(points_station: npt.ArrayLike, axis: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``points_station`` as (N, 3) floats and ``axis`` broadcast to (N,), each 0 or 1 (else ValueError)."""
    P = np.asarray(points_station, dtype=float)
    if P.ndim == 1:
        P = P[None, :]
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points_station must be (N, 3), got {P.shape}")
    ax = np.broadcast_to(np.asarray(axis, dtype=np.intp), (P.shape[0],))
    if np.any((ax != 0) & (ax != 1)):
        raise ValueError("axis must be 0 or 1")
    return P, ax


def evaluate(points_station: npt.ArrayLike, cal_stacked: np.ndarray, axis: npt.ArrayLike, generation: int,
             want_jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Angles (N,) of station-frame points (N, 3) for ``axis`` with a generation's model and the
    calibration ``cal_stacked`` (``LighthouseCalibration.stacked()``), and with ``want_jacobian``
    their derivative (N, 3) by the point (rad/m); input validated."""
    P, ax = _prepare(points_station, axis)
    ang, J = angles_batch(np.ascontiguousarray(P, dtype=np.float64), np.ascontiguousarray(ax, dtype=np.int64),
                          np.ascontiguousarray(cal_stacked, dtype=np.float64), generation, want_jacobian)
    return ang, (J if want_jacobian else None)


def evaluate_both_axes(points_station: npt.ArrayLike, cal_stacked: np.ndarray, generation: int) -> np.ndarray:
    """Both axes at once: (N, 2) with column 0 = axis 0, column 1 = axis 1."""
    P = np.atleast_2d(np.asarray(points_station, dtype=float))
    n = P.shape[0]
    both = evaluate(np.concatenate([P, P]), cal_stacked, np.repeat([0, 1], n), generation, False)[0]
    return np.stack([both[:n], both[n:]], axis=1)
