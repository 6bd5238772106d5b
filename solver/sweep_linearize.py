"""One sweep from its raw hits to the rows of its linearised light factor, in one compiled call.

The fusion estimator needs, per sweep and keyframe: which hits are usable (a sensor of the model, a
finite angle), where each hit's sensor was relative to the keyframe's body frame
(:meth:`solver.imu_integrals.ImuIntegrals.body_points`: the IMU-measured motion over the hit's time
offset), and the sweep factor's raw residuals, whitened Huber-weighted residuals and Jacobians at
the keyframe's state (:func:`solver.sweep_factor.sweep_residuals`).  Done as three calls from
Python that was half of the per-sweep cost (argument conversion and dispatch of each); this module
is the same arithmetic, by the same compiled functions, behind one call.

Units as in those modules: hit times in 48 MHz ticks, the IMU integrals' clock in seconds from
their ``t0`` tick, positions in metres, angles in radians, the pose ``T_world_device`` 4x4.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from solver.imu_integrals import ImuIntegrals, _body_points
from solver.sweep_factor import SweepData, sweep_residuals
from solver.units import TICKS_PER_SECOND

ArrayF = npt.NDArray[np.float64]


@njit(cache=True, nogil=True)
def _linearize(t, w, f, Cw, Cf, Df, t0_tick, kf_tick, hit_tick, sensor, angle, P, bw, bf,
               T_wd, vel, Rws, tws, cal, generation, axis, inv_sigma, huber_k,
               sensor_out, angle_out, dt_out, body_out, axis_out, raw, r, Jx, Jv):  # pragma: no cover - compiled
    """Usable hits compacted to the front of the ``*_out`` rows; returns their number ``m`` and how
    many of them are beyond Huber's ``huber_k`` sigmas."""
    n_model = P.shape[0]
    m = 0
    for i in range(sensor.shape[0]):
        s = sensor[i]
        a = angle[i]
        if s < 0 or s >= n_model or not np.isfinite(a):
            continue
        sensor_out[m] = s
        angle_out[m] = a
        dt_out[m] = (hit_tick[i] - t0_tick) / TICKS_PER_SECOND  # (made relative below)
        axis_out[m] = axis
        m += 1
    if m == 0:
        return 0, 0
    q = dt_out[:m].copy()
    ref = (kf_tick - t0_tick) / TICKS_PER_SECOND
    pts = np.empty((m, 3))
    for k in range(m):
        for j in range(3):
            pts[k, j] = P[sensor_out[k], j]
    _body_points(t, w, f, Cw, Cf, Df, ref, q, pts, bw, bf, body_out[:m])
    for k in range(m):
        dt_out[k] = q[k] - ref
    n_out = sweep_residuals(T_wd, vel, body_out[:m], dt_out[:m], Rws, tws, cal, generation, axis_out[:m],
                            angle_out[:m], inv_sigma, huber_k, r[:m], Jx[:m], Jv[:m], raw[:m])
    return m, n_out


def linearize_sweep(imu: ImuIntegrals, keyframe_tick: int, hit_tick: npt.ArrayLike, sensor: npt.ArrayLike,
                    angle: npt.ArrayLike, axis: int, points_m: ArrayF, gyro_bias: ArrayF, accel_bias: ArrayF,
                    T_world_device: ArrayF, velocity: ArrayF, T_world_station: ArrayF, cal: ArrayF,
                    generation: int, sigma_rad: float, huber_k: float,
                    R_world_station: ArrayF | None = None, t_world_station: ArrayF | None = None):
    """The usable hits of one ``axis`` sweep linearised at a keyframe (see the module docstring).

    Returns None when no hit is usable, else ``(data, sensor, raw, r, Jx, Jv, n_huber)``: the
    :class:`solver.sweep_factor.SweepData` of the usable hits, their sensor indices, raw residuals
    (rad, predicted - measured), whitened Huber-weighted residuals, Jacobians on the pose tangent
    (N, 6) and on the world velocity (N, 3), Fortran-ordered, and how many hits are beyond Huber's
    ``huber_k`` sigmas at this state.  ``R_world_station``,
    ``t_world_station``: the station pose's parts as contiguous arrays, if the caller keeps them."""
    if R_world_station is None or t_world_station is None:
        R_world_station = np.ascontiguousarray(T_world_station[:3, :3])
        t_world_station = np.ascontiguousarray(T_world_station[:3, 3])
    se = np.ascontiguousarray(sensor, np.int64)
    n = se.size
    sensor_out = np.empty(n, np.int64)
    angle_out = np.empty(n)
    dt = np.empty(n)
    body = np.empty((n, 3))
    ax = np.empty(n, np.int64)
    raw, r = np.empty(n), np.empty(n)
    Jx = np.empty((n, 6), order="F")
    Jv = np.empty((n, 3), order="F")
    m, n_huber = _linearize(imu.t, imu.w, imu.f, imu.Cw, imu.Cf, imu.Df, np.int64(imu.t0), np.int64(keyframe_tick),
                   np.ascontiguousarray(hit_tick, np.int64), se, np.ascontiguousarray(angle, np.float64),
                   np.ascontiguousarray(points_m, np.float64),
                   np.ascontiguousarray(gyro_bias, np.float64), np.ascontiguousarray(accel_bias, np.float64),
                   np.ascontiguousarray(T_world_device, np.float64), np.ascontiguousarray(velocity, np.float64),
                   R_world_station, t_world_station,
                   cal, np.int64(generation), np.int64(axis), 1.0 / sigma_rad, float(huber_k),
                   sensor_out, angle_out, dt, body, ax, raw, r, Jx, Jv)
    if m == 0:
        return None
    if m < n:
        sensor_out, angle_out, dt, body, ax = sensor_out[:m], angle_out[:m], dt[:m], body[:m], ax[:m]
        raw, r, Jx, Jv = raw[:m], r[:m], np.asfortranarray(Jx[:m]), np.asfortranarray(Jv[:m])
    data = SweepData(body, dt, ax, angle_out, T_world_station, cal, int(generation), sigma_rad, huber_k)
    return data, sensor_out, raw, r, Jx, Jv, int(n_huber)
