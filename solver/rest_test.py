"""The IMU's at-rest test over a window of samples, compiled (one call per keyframe).

A device is taken to be at rest over a window of IMU samples (body frame; rates rad/s, specific
forces m/s^2) when all of these hold:

* the bias-corrected rate is small: ``|mean(w - b_g)| <= gyro_rad_s`` and every sample's
  ``|w_i - b_g| <= 3 gyro_rad_s``;
* the specific force is steady: its standard deviation on each axis ``<= accel_m_s2``;
* it is gravity alone: ``|R (mean(f) - b_a) - (0, 0, g)| <= 2 accel_m_s2`` with ``R`` the body's
  attitude in the world (z up) and ``g = 9.80665`` m/s^2;
* the velocity it implies stays put: ``|sum_{i<=k} (f_i - mean(f)) dt| <= dv_m_s`` for every ``k``
  (``dt`` the sample period, s).  This catches what the standard deviation does not: a slow
  oscillation (a robot's settling after a stop: 4 mm/s at 6 Hz is 0.15 m/s^2) and the first
  tens of milliseconds of a smooth start, when the velocity is already mm/s.

(An IMU alone cannot tell a constant velocity from rest; the caller also checks its velocity.)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from solver.units import GRAVITY_M_S2


@njit(cache=True, nogil=True)
def rest_excursion(accel, gyro, bias_gyro, bias_accel, R_world_body, gyro_rad_s, accel_m_s2, dt_s):  # pragma: no cover
    """The test of the module docstring on ``accel``, ``gyro`` (N, 3), N >= 1, with the sample period
    ``dt_s`` (s): ``inf`` when any condition but the velocity's fails, else the velocity excursion
    ``max_k |sum_{i<=k} (f_i - mean(f)) dt|`` (m/s), for the caller to hold against its ``dv_m_s``."""
    n = accel.shape[0]
    mw0 = mw1 = mw2 = 0.0
    lim2 = (3.0 * gyro_rad_s) ** 2
    for i in range(n):
        a = gyro[i, 0] - bias_gyro[0]
        b = gyro[i, 1] - bias_gyro[1]
        c = gyro[i, 2] - bias_gyro[2]
        if a * a + b * b + c * c > lim2:
            return np.inf
        mw0 += a
        mw1 += b
        mw2 += c
    mw0 /= n
    mw1 /= n
    mw2 /= n
    if mw0 * mw0 + mw1 * mw1 + mw2 * mw2 > gyro_rad_s * gyro_rad_s:
        return np.inf
    mf = np.zeros(3)
    for i in range(n):
        for j in range(3):
            mf[j] += accel[i, j]
    mf /= n
    for j in range(3):
        v = 0.0
        for i in range(n):
            d = accel[i, j] - mf[j]
            v += d * d
        if v / n > accel_m_s2 * accel_m_s2:
            return np.inf
    s = 0.0
    for r in range(3):
        fw = 0.0
        for j in range(3):
            fw += R_world_body[r, j] * (mf[j] - bias_accel[j])
        if r == 2:
            fw -= GRAVITY_M_S2
        s += fw * fw
    if s > (2.0 * accel_m_s2) ** 2:
        return np.inf
    v0 = v1 = v2 = 0.0
    worst = 0.0
    for i in range(n):
        v0 += (accel[i, 0] - mf[0]) * dt_s
        v1 += (accel[i, 1] - mf[1]) * dt_s
        v2 += (accel[i, 2] - mf[2]) * dt_s
        worst = max(worst, v0 * v0 + v1 * v1 + v2 * v2)
    return np.sqrt(worst)
