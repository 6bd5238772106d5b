"""Running integrals of an IMU stream: means over any interval and the relative motion at any time.

An IMU sample ``i`` at ``t_i`` (48 MHz ticks) holds a specific force ``f_i`` (m/s^2) and an angular
rate ``w_i`` (rad/s), both already in the **body frame** (the device's ``modelPoints`` frame) unless
the caller says otherwise.  Between samples the signals are linear; before the first and after the
last sample they are constant.

:class:`ImuIntegrals` keeps, at every sample time, the exact integrals of that piecewise-linear
signal: ``C_w(t) = int w``, ``C_f(t) = int f`` and ``D_f(t) = int C_f`` (per interval of length
``h``: ``C_{k+1} = C_k + h (x_k + x_{k+1}) / 2`` and ``D_{k+1} = D_k + h C_k + h^2 (2 f_k + f_{k+1}) / 6``),
and evaluates them at any query time exactly (compiled, vectorised over queries), so that:

* :meth:`mean` gives the mean of ``w`` and ``f`` over ``[a, b]`` (what an IMU would report had it
  integrated over that interval; used to pre-average samples for GTSAM's preintegration);
* :meth:`relative_motion` gives, for a body whose frame at time ``t_ref`` is the reference, where it
  is at ``t`` relative to that frame, without gravity and initial velocity:
  ``dR(t) = Exp(int_{t_ref}^t w)`` and ``dp(t) = int_{t_ref}^t int_{t_ref}^s f``.  With the state at
  ``t_ref`` (``R``, ``p``, world velocity ``v``, gravity ``g`` = (0, 0, -9.80665) m/s^2), a point
  ``s`` of the body is at ``p + v dt + g dt^2 / 2 + R (dp + dR s)`` at time ``t``, to second order in
  the rotation during ``dt`` (a few milliseconds: the neglected term is below a micrometre);
* :meth:`body_points` gives ``dp + dR s`` for many (time, point) pairs in one compiled call.

Samples can be appended (:meth:`append`) and old ones dropped (:meth:`trim_before`) without
recomputing the rest.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from solver.se3 import so3_exp_batch
from solver.units import TICKS_PER_SECOND

ArrayF = npt.NDArray[np.float64]


@njit(cache=True, nogil=True)
def _extend(t, w, f, Cw, Cf, Df, start):  # pragma: no cover - compiled
    """Fill Cw, Cf, Df from index ``start`` on (rows before it are already set)."""
    for k in range(max(start, 1), t.shape[0]):
        h = t[k] - t[k - 1]
        for j in range(3):
            Cw[k, j] = Cw[k - 1, j] + 0.5 * h * (w[k - 1, j] + w[k, j])
            Cf[k, j] = Cf[k - 1, j] + 0.5 * h * (f[k - 1, j] + f[k, j])
            Df[k, j] = Df[k - 1, j] + h * Cf[k - 1, j] + h * h * (2.0 * f[k - 1, j] + f[k, j]) / 6.0


@njit(cache=True, nogil=True)
def _eval(t, w, f, Cw, Cf, Df, q, outCw, outCf, outDf):  # pragma: no cover - compiled
    """The three integrals at query times q (seconds on the integrals' own clock)."""
    n = t.shape[0]
    for m in range(q.shape[0]):
        x = q[m]
        i = np.searchsorted(t, x, side="right") - 1
        if i < 0:
            i = 0
        if i > n - 1:
            i = n - 1
        h = x - t[i]
        inside = (i < n - 1) and h >= 0.0
        span = t[i + 1] - t[i] if i < n - 1 else 0.0
        for j in range(3):
            sw = (w[i + 1, j] - w[i, j]) / span if inside and span > 0 else 0.0
            sf = (f[i + 1, j] - f[i, j]) / span if inside and span > 0 else 0.0
            outCw[m, j] = Cw[i, j] + w[i, j] * h + 0.5 * sw * h * h
            outCf[m, j] = Cf[i, j] + f[i, j] * h + 0.5 * sf * h * h
            outDf[m, j] = Df[i, j] + Cf[i, j] * h + 0.5 * f[i, j] * h * h + sf * h * h * h / 6.0


@njit(cache=True, nogil=True)
def _exp_apply(phi, s, out):  # pragma: no cover - compiled
    """out += Exp(phi) s (Rodrigues), one vector."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if th2 < 1e-16:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = np.sqrt(th2)
        a = np.sin(th) / th
        b = (1.0 - np.cos(th)) / th2
    cx = phi[1] * s[2] - phi[2] * s[1]
    cy = phi[2] * s[0] - phi[0] * s[2]
    cz = phi[0] * s[1] - phi[1] * s[0]
    ccx = phi[1] * cz - phi[2] * cy
    ccy = phi[2] * cx - phi[0] * cz
    ccz = phi[0] * cy - phi[1] * cx
    out[0] += s[0] + a * cx + b * ccx
    out[1] += s[1] + a * cy + b * ccy
    out[2] += s[2] + a * cz + b * ccz


@njit(cache=True, nogil=True)
def half_step_forces(w, f, dts, bias_gyro, g_body, out):  # pragma: no cover - compiled
    """For GTSAM's preintegration, which applies a step's force at the step's start: ``out_i =
    Exp((w_i - b_g) dt_i / 2) f_i``, the force turned by half the step's rotation (midpoint rule).
    Rates rad/s, forces m/s^2, steps s; ``g_body`` is gravity's specific force in the body (m/s^2).
    Returns ``(max_i |f_i - g_body|, max_i |w_i - b_g|)``: the largest force beyond gravity and
    the largest bias-corrected rate."""
    a_dyn = 0.0
    w_mag = 0.0
    phi = np.empty(3)
    for i in range(w.shape[0]):
        h = 0.5 * dts[i]
        for j in range(3):
            phi[j] = (w[i, j] - bias_gyro[j]) * h
        out[i, 0] = 0.0
        out[i, 1] = 0.0
        out[i, 2] = 0.0
        _exp_apply(phi, f[i], out[i])
        da = np.sqrt((f[i, 0] - g_body[0]) ** 2 + (f[i, 1] - g_body[1]) ** 2 + (f[i, 2] - g_body[2]) ** 2)
        wm = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]) / h if h > 0 else 0.0
        a_dyn = max(a_dyn, da)
        w_mag = max(w_mag, wm)
    return a_dyn, w_mag


@njit(cache=True, nogil=True)
def _preintegration_steps(t, w, f, Cw, Cf, Df, t0_tc, t1_tc, origin_tc, n, bias_gyro, g_body):  # pragma: no cover
    """The ``n`` equal steps of ``[t0_tc, t1_tc]`` (ticks; edges at whole ticks): each step's mean rate
    (rad/s), its mean force turned by half its rotation (:func:`half_step_forces`, m/s^2) and its
    length (s), with the largest force beyond gravity and the largest bias-corrected rate."""
    span = t1_tc - t0_tc
    q = np.empty(n + 1)
    for i in range(n + 1):
        q[i] = ((t0_tc + (i * span) // n) - origin_tc) / TICKS_PER_SECOND
    Cw_q = np.empty((n + 1, 3))
    Cf_q = np.empty((n + 1, 3))
    Df_q = np.empty((n + 1, 3))
    _eval(t, w, f, Cw, Cf, Df, q, Cw_q, Cf_q, Df_q)
    ws = np.empty((n, 3))
    fs = np.empty((n, 3))
    dts = np.empty(n)
    for i in range(n):
        d = q[i + 1] - q[i]
        dts[i] = d
        safe = d if d > 0 else 1.0
        for j in range(3):
            ws[i, j] = (Cw_q[i + 1, j] - Cw_q[i, j]) / safe
            fs[i, j] = (Cf_q[i + 1, j] - Cf_q[i, j]) / safe
    f_mid = np.empty((n, 3))
    a_dyn, w_mag = half_step_forces(ws, fs, dts, bias_gyro, g_body, f_mid)
    return ws, f_mid, dts, a_dyn, w_mag


@njit(cache=True, nogil=True)
def _body_points(t, w, f, Cw, Cf, Df, r, q, pts, bw, bf, out):  # pragma: no cover - compiled
    """out[m] = dp(q[m]) + Exp(phi(q[m])) pts[m] relative to time r (see the module docstring)."""
    one = np.empty(1)
    one[0] = r
    Cw_r = np.empty((1, 3))
    Cf_r = np.empty((1, 3))
    Df_r = np.empty((1, 3))
    _eval(t, w, f, Cw, Cf, Df, one, Cw_r, Cf_r, Df_r)
    Cw_q = np.empty((q.shape[0], 3))
    Cf_q = np.empty((q.shape[0], 3))
    Df_q = np.empty((q.shape[0], 3))
    _eval(t, w, f, Cw, Cf, Df, q, Cw_q, Cf_q, Df_q)
    phi = np.empty(3)
    for m in range(q.shape[0]):
        dt = q[m] - r
        for j in range(3):
            phi[j] = Cw_q[m, j] - Cw_r[0, j] - bw[j] * dt
            out[m, j] = Df_q[m, j] - Df_r[0, j] - Cf_r[0, j] * dt - 0.5 * bf[j] * dt * dt
        _exp_apply(phi, pts[m], out[m])


class ImuIntegrals:
    """Integrals of a stretch of IMU samples (see the module docstring).

    :param timecode: (N,) int64 sample times, 48 MHz ticks, increasing.
    :param gyro_body: (N, 3) rad/s; :param accel_body: (N, 3) specific force, m/s^2.
    """

    def __init__(self, timecode: npt.ArrayLike, gyro_body: npt.ArrayLike, accel_body: npt.ArrayLike) -> None:
        tc = np.asarray(timecode, np.int64).reshape(-1)
        if tc.size == 0:
            raise ValueError("ImuIntegrals needs at least one sample")
        self.t0 = int(tc[0])
        self.tc = np.zeros(0, np.int64)
        self.t = np.zeros(0)
        self.w = np.zeros((0, 3))
        self.f = np.zeros((0, 3))
        self.Cw = np.zeros((0, 3))
        self.Cf = np.zeros((0, 3))
        self.Df = np.zeros((0, 3))
        self.append(tc, gyro_body, accel_body)

    # ------------------------------------------------------------------ growing and trimming
    def append(self, timecode: npt.ArrayLike, gyro_body: npt.ArrayLike, accel_body: npt.ArrayLike) -> None:
        """Add samples after the last one (times must increase)."""
        tc = np.asarray(timecode, np.int64).reshape(-1)
        if tc.size == 0:
            return
        if self.tc.size and tc[0] <= self.tc[-1]:
            raise ValueError("ImuIntegrals.append: sample times must increase")
        if np.any(np.diff(tc) <= 0):
            raise ValueError("ImuIntegrals: sample times must increase")
        n0 = self.tc.size
        self.tc = np.concatenate([self.tc, tc])
        self.t = np.concatenate([self.t, (tc - self.t0) / TICKS_PER_SECOND])
        self.w = np.concatenate([self.w, np.asarray(gyro_body, float).reshape(-1, 3)])
        self.f = np.concatenate([self.f, np.asarray(accel_body, float).reshape(-1, 3)])
        pad = np.zeros((tc.size, 3))
        self.Cw = np.concatenate([self.Cw, pad])
        self.Cf = np.concatenate([self.Cf, pad])
        self.Df = np.concatenate([self.Df, pad.copy()])
        _extend(self.t, self.w, self.f, self.Cw, self.Cf, self.Df, n0)

    def trim_before(self, timecode: int, keep: int = 2) -> None:
        """Drop the samples before ``timecode`` (ticks), keeping at least ``keep``; the integrals are
        re-based on the new first sample (differences, hence every result, are unchanged)."""
        i = int(np.searchsorted(self.tc, timecode)) - 1
        i = min(i, self.tc.size - keep)
        if i <= 0:
            return
        Cw0, Cf0, Df0, t_i = self.Cw[i].copy(), self.Cf[i].copy(), self.Df[i].copy(), self.t[i]
        sl = slice(i, None)
        self.tc, self.w, self.f = self.tc[sl], self.w[sl], self.f[sl]
        self.t = self.t[sl]
        self.Cw = self.Cw[sl] - Cw0
        self.Cf = self.Cf[sl] - Cf0
        self.Df = self.Df[sl] - Df0 - np.outer(self.t - t_i, Cf0)

    # ------------------------------------------------------------------ queries
    @property
    def first(self) -> int:
        return int(self.tc[0])

    @property
    def last(self) -> int:
        return int(self.tc[-1])

    def seconds(self, timecode: npt.ArrayLike) -> ArrayF:
        return (np.asarray(timecode, np.int64) - self.t0) / TICKS_PER_SECOND

    def _at(self, q_s: ArrayF) -> tuple[ArrayF, ArrayF, ArrayF]:
        q = np.ascontiguousarray(np.atleast_1d(np.asarray(q_s, float)))
        a, b, c = np.empty((q.size, 3)), np.empty((q.size, 3)), np.empty((q.size, 3))
        _eval(self.t, self.w, self.f, self.Cw, self.Cf, self.Df, q, a, b, c)
        return a, b, c

    def mean(self, a_tc: npt.ArrayLike, b_tc: npt.ArrayLike) -> tuple[ArrayF, ArrayF]:
        """Mean angular rate (Q, 3) and specific force (Q, 3) over the intervals [a, b] (ticks, b > a)."""
        a, b = np.atleast_1d(self.seconds(a_tc)), np.atleast_1d(self.seconds(b_tc))
        Cwa, Cfa, _ = self._at(a)
        Cwb, Cfb, _ = self._at(b)
        d = (b - a)[:, None]
        safe = np.where(d > 0, d, 1.0)
        return (Cwb - Cwa) / safe, (Cfb - Cfa) / safe

    def preintegration_steps(self, t0_tc: int, t1_tc: int, n: int, bias_gyro: ArrayF, g_body: ArrayF
                             ) -> tuple[ArrayF, ArrayF, ArrayF, float, float]:
        """``[t0_tc, t1_tc]`` (ticks) in ``n`` equal steps for GTSAM's preintegration, one compiled call:
        ``(w (n, 3) rad/s, f_mid (n, 3) m/s^2, dt (n,) s, a_dyn, w_mag)``: each step's mean rate
        (:meth:`mean` over each step), its mean force turned by half the step's rotation (``bias_gyro``
        removed; :func:`half_step_forces`), and the largest force beyond ``g_body`` (gravity's
        specific force in the body, m/s^2) and bias-corrected rate over the steps."""
        return _preintegration_steps(self.t, self.w, self.f, self.Cw, self.Cf, self.Df, int(t0_tc), int(t1_tc),
                                     self.t0, int(n), bias_gyro, g_body)

    def relative_motion(self, t_ref_tc: int, t_tc: npt.ArrayLike, R_body_imu: npt.ArrayLike | None = None,
                        gyro_bias: npt.ArrayLike | None = None, accel_bias: npt.ArrayLike | None = None
                        ) -> tuple[ArrayF, ArrayF, ArrayF]:
        """(dt (Q,) s, dR (Q, 3, 3), dp (Q, 3) m) of the body at times ``t_tc`` relative to its own
        frame at ``t_ref_tc`` (see the module docstring).  ``gyro_bias`` / ``accel_bias`` (the frame
        of the signals) are subtracted, and the result is rotated into the body by ``R_body_imu``
        when the signals are in an IMU frame."""
        q = np.atleast_1d(self.seconds(t_tc)).astype(float)
        r = float(self.seconds(t_ref_tc))
        Cw_r, Cf_r, Df_r = self._at(np.array([r]))
        Cw, _, Df = self._at(q)
        dt = q - r
        phi = Cw - Cw_r
        dp = Df - Df_r - Cf_r * dt[:, None]
        if gyro_bias is not None:
            phi = phi - np.outer(dt, np.asarray(gyro_bias, float))
        if accel_bias is not None:
            dp = dp - 0.5 * np.outer(dt * dt, np.asarray(accel_bias, float))
        if R_body_imu is not None:
            Rb = np.asarray(R_body_imu, float)
            phi = phi @ Rb.T
            dp = dp @ Rb.T
        return dt, so3_exp_batch(phi), dp

    def body_points(self, t_ref_tc: int, t_tc: npt.ArrayLike, points: npt.ArrayLike,
                    gyro_bias: npt.ArrayLike | None = None, accel_bias: npt.ArrayLike | None = None
                    ) -> tuple[ArrayF, ArrayF]:
        """(dt (Q,) s, ``dp + dR s`` (Q, 3) m): body-frame points ``points`` (Q, 3) at times ``t_tc``
        expressed in the body frame at ``t_ref_tc`` (body-frame signals only), one compiled pass."""
        q = np.ascontiguousarray(np.atleast_1d(self.seconds(t_tc)).astype(float))
        r = float(self.seconds(t_ref_tc))
        out = np.zeros((q.size, 3))
        bw = np.zeros(3) if gyro_bias is None else np.asarray(gyro_bias, float)
        bf = np.zeros(3) if accel_bias is None else np.asarray(accel_bias, float)
        _body_points(self.t, self.w, self.f, self.Cw, self.Cf, self.Df, r, q,
                     np.ascontiguousarray(np.asarray(points, float).reshape(-1, 3)), bw, bf, out)
        return q - r, out
