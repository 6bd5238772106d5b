"""Running integrals of an IMU stream: means over any interval and the relative motion at any time.

An IMU sample ``i`` at ``t_i`` (48 MHz ticks) holds a specific force ``f_i`` (m/s^2) and an angular
rate ``w_i`` (rad/s), both already in the **body frame** (the device's ``modelPoints`` frame:
rotated by ``R_trackref_imu``) and bias-corrected by the caller.  Between samples the signals are
taken as linear (trapezoid rule); before the first and after the last sample as constant.

:class:`ImuIntegrals` keeps the cumulative integrals ``C_w(t) = int w``, ``C_f(t) = int f`` and
``D_f(t) = int C_f`` at the sample times, so that, vectorised over many query times:

* :meth:`mean` gives the mean of ``w`` and ``f`` over ``[a, b]`` (the measurement an IMU would
  report if it had integrated over that interval; used to pre-average samples for GTSAM's
  preintegration: one step per few milliseconds instead of one per sample);
* :meth:`relative_motion` gives, for a body at rest-frame time ``t_k``, where it is at ``t``
  relative to its own frame at ``t_k``, without gravity and initial velocity:
  ``dR(t) = Exp(int_{t_k}^t w)`` and ``dp(t) = int_{t_k}^t int_{t_k}^s f``.  With the state at
  ``t_k`` (``R``, ``p``, world velocity ``v``, gravity ``g`` = (0, 0, -9.80665) m/s^2), a point
  ``s`` of the body is at ``p + v dt + g dt^2 / 2 + R (dp + dR s)`` at time ``t``, to second order
  in the rotation during ``dt`` (a few milliseconds: the neglected term is below a micrometre).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from solver.se3 import so3_exp_batch

ArrayF = npt.NDArray[np.float64]
TICKS_PER_SECOND = 48_000_000


def _cumtrapz(t_s: ArrayF, x: ArrayF) -> ArrayF:
    """Cumulative trapezoid integral of x (N, 3) over t_s (N,), 0 at the first sample."""
    out = np.zeros_like(x)
    if len(t_s) > 1:
        dt = np.diff(t_s)[:, None]
        out[1:] = np.cumsum(0.5 * (x[1:] + x[:-1]) * dt, axis=0)
    return out


class ImuIntegrals:
    """Integrals of one stretch of IMU samples (see the module docstring).

    :param timecode: (N,) int64 sample times, 48 MHz ticks, increasing.
    :param gyro_body: (N, 3) rad/s; :param accel_body: (N, 3) specific force, m/s^2.
    """

    def __init__(self, timecode: npt.ArrayLike, gyro_body: npt.ArrayLike, accel_body: npt.ArrayLike) -> None:
        self.tc = np.asarray(timecode, np.int64)
        if self.tc.size == 0:
            raise ValueError("ImuIntegrals needs at least one sample")
        self.t0 = int(self.tc[0])
        self.t = (self.tc - self.t0) / TICKS_PER_SECOND
        self.w = np.asarray(gyro_body, float).reshape(-1, 3)
        self.f = np.asarray(accel_body, float).reshape(-1, 3)
        self.Cw = _cumtrapz(self.t, self.w)
        self.Cf = _cumtrapz(self.t, self.f)
        self.Df = _cumtrapz(self.t, self.Cf)

    @property
    def first(self) -> int:
        return int(self.tc[0])

    @property
    def last(self) -> int:
        return int(self.tc[-1])

    def _at(self, q_s: ArrayF) -> tuple[ArrayF, ArrayF, ArrayF]:
        """(Cw, Cf, Df) at query times q_s (seconds from t0), each (Q, 3); linear signal between
        samples (so C quadratic, D cubic: evaluated exactly by the trapezoid of the bracketing
        samples), constant signal outside."""
        t, n = self.t, len(self.t)
        i = np.clip(np.searchsorted(t, q_s, side="right") - 1, 0, n - 1)
        h = q_s - t[i]  # >= 0 inside and after the end; < 0 before the start
        j = np.minimum(i + 1, n - 1)
        span = t[j] - t[i]
        inside = (span > 0) & (h >= 0) & (h <= span)
        slope = np.where(inside[:, None], (self.w[j] - self.w[i]) / np.where(span > 0, span, 1.0)[:, None], 0.0)
        fslope = np.where(inside[:, None], (self.f[j] - self.f[i]) / np.where(span > 0, span, 1.0)[:, None], 0.0)
        hh = h[:, None]
        Cw = self.Cw[i] + self.w[i] * hh + 0.5 * slope * hh * hh
        Cf = self.Cf[i] + self.f[i] * hh + 0.5 * fslope * hh * hh
        Df = self.Df[i] + self.Cf[i] * hh + 0.5 * self.f[i] * hh * hh + fslope * hh ** 3 / 6.0
        return Cw, Cf, Df

    def seconds(self, timecode: npt.ArrayLike) -> ArrayF:
        return (np.asarray(timecode, np.int64) - self.t0) / TICKS_PER_SECOND

    def mean(self, a_tc: npt.ArrayLike, b_tc: npt.ArrayLike) -> tuple[ArrayF, ArrayF]:
        """Mean angular rate (Q, 3) and specific force (Q, 3) over the intervals [a, b] (ticks)."""
        a, b = self.seconds(a_tc), self.seconds(b_tc)
        Cwa, Cfa, _ = self._at(np.atleast_1d(a))
        Cwb, Cfb, _ = self._at(np.atleast_1d(b))
        d = np.atleast_1d(b - a)[:, None]
        safe = np.where(d > 0, d, 1.0)
        return (Cwb - Cwa) / safe, (Cfb - Cfa) / safe

    def relative_motion(self, t_ref_tc: int, t_tc: npt.ArrayLike, R_body_imu: npt.ArrayLike | None = None,
                        gyro_bias: npt.ArrayLike | None = None, accel_bias: npt.ArrayLike | None = None
                        ) -> tuple[ArrayF, ArrayF, ArrayF]:
        """(dt (Q,) s, dR (Q, 3, 3), dp (Q, 3) m) of the body at times ``t_tc`` relative to its own
        frame at ``t_ref_tc`` (see the module docstring).  The integrals are of the signals as given;
        ``gyro_bias`` / ``accel_bias`` (same frame as the signals) are subtracted and the result is
        rotated into the body by ``R_body_imu`` when the signals are in an IMU frame."""
        q = self.seconds(t_tc)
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
