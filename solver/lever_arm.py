"""The IMU's specific force moved from its own position to the body origin.

An IMU at ``r`` (body frame, metres) on a rotating body reads, beyond the body origin's specific
force ``f_0``, the lever arm's tangential and centrifugal accelerations::

    f_imu = f_0 + dw x r + w x (w x r)        (body axes, m/s^2; w rad/s, dw rad/s^2)

so ``f_0 = f_imu - dw x r - w x (w x r)``.  The angular acceleration ``dw`` comes from the gyro,
which is noisy: a central difference of consecutive samples has a noise of
``sigma_w / (sqrt(2) dt)``, which grows with the rate (at 1 kHz and 3e-4 rad/s/sqrt(Hz), 6.7 rad/s^2,
0.44 m/s^2 at 6.5 cm: three times the accelerometer's own noise; at 250 Hz it is as large as the
accelerometer's).  Here ``dw`` is the least-squares slope of the rate over the samples within
``half_width_s`` on either side (fewer at the ends of the samples given: one-sided there), which
keeps the noise of the force near the accelerometer's and errs only on the third derivative of the
rate (``h^2 / 6 * w'''`` for a window of +-h).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from solver.se3 import cross_rows

ArrayF = npt.NDArray[np.float64]


@njit(cache=True, nogil=True)
def _rate_slopes(t, w, half, out):  # pragma: no cover - compiled
    n = t.shape[0]
    lo = 0
    hi = 0
    for i in range(n):
        while t[lo] < t[i] - half:
            lo += 1
        if hi < i + 1:
            hi = i + 1
        while hi < n and t[hi] <= t[i] + half:
            hi += 1
        a, b = lo, hi
        if b - a < 3:  # at least the neighbours
            a = max(0, i - 1)
            b = min(n, i + 2)
        if b - a < 2:
            out[i, 0] = out[i, 1] = out[i, 2] = 0.0
            continue
        tm = 0.0
        for j in range(a, b):
            tm += t[j]
        tm /= b - a
        stt = 0.0
        for j in range(a, b):
            stt += (t[j] - tm) * (t[j] - tm)
        for c in range(3):
            wm = 0.0
            for j in range(a, b):
                wm += w[j, c]
            wm /= b - a
            s = 0.0
            for j in range(a, b):
                s += (t[j] - tm) * (w[j, c] - wm)
            out[i, c] = s / stt if stt > 0.0 else 0.0


def angular_acceleration(t_s: npt.ArrayLike, w: npt.ArrayLike, half_width_s: float) -> ArrayF:
    """Per sample, the least-squares slope (rad/s^2) of the rates ``w`` (N, 3, rad/s) at times
    ``t_s`` (N,, seconds, increasing) over the samples within ``half_width_s`` of it."""
    t = np.ascontiguousarray(t_s, np.float64)
    ww = np.ascontiguousarray(w, np.float64).reshape(-1, 3)
    out = np.zeros_like(ww)
    if t.size:
        _rate_slopes(t, ww, float(half_width_s), out)
    return out


def force_at_origin(f_imu: npt.ArrayLike, w: npt.ArrayLike, dw: npt.ArrayLike, r: npt.ArrayLike) -> ArrayF:
    """``f_0 = f_imu - dw x r - w x (w x r)`` row by row (body axes, m/s^2; ``r`` (3,) metres)."""
    f = np.asarray(f_imu, np.float64)
    w = np.asarray(w, np.float64)
    r = np.broadcast_to(np.asarray(r, np.float64), f.shape)
    return f - cross_rows(np.asarray(dw, np.float64), r) - cross_rows(w, cross_rows(w, r))
