"""solver.sweep_linearize: one compiled call from a sweep's raw hits to its factor rows.

It must equal the two steps it fuses: :meth:`solver.imu_integrals.ImuIntegrals.body_points` (where
each hit's sensor was in the keyframe's body frame) and :meth:`solver.sweep_factor.SweepData.linearize`
(raw and whitened residuals, Jacobians), on the usable hits only (sensor in the model, finite angle),
in their order; and count the hits beyond Huber's k.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from conftest import real_calibrations

from solver.imu_integrals import ImuIntegrals
from solver.sweep_factor import SweepData
from solver.sweep_linearize import linearize_sweep

TICKS = 48_000_000


def _scene(seed: int, generation: int):
    rng = np.random.default_rng(seed)
    n_imu = 400  # 1 kHz for 0.4 s, a turning, accelerating body
    tc = 1_000_000 + np.arange(n_imu, dtype=np.int64) * (TICKS // 1000)
    t = (tc - tc[0]) / TICKS
    gyro = np.stack([np.sin(3 * t), 0.5 * np.cos(2 * t), 0.2 + 0 * t], axis=1)
    accel = np.stack([np.cos(t), np.sin(2 * t), 9.8 + 0.3 * t], axis=1)
    imu = ImuIntegrals(tc, gyro, accel)
    P = rng.uniform(-0.06, 0.06, (24, 3))
    T_ws = np.eye(4)
    T_ws[:3, 3] = [0.3, -0.2, 2.5]
    T_ws[:3, :3] = gtsam.Rot3.Rx(np.pi).matrix()  # looking down at the device
    pose = gtsam.Pose3(gtsam.Rot3.Ypr(0.3, -0.2, 0.1), np.array([0.1, 0.05, 0.2]))
    vel = np.array([0.4, -0.3, 0.1])
    kf_tc = int(tc[200])
    n = 14
    sensor = rng.integers(0, 24, n).astype(np.int64)
    hit_tc = kf_tc + rng.integers(-TICKS // 100, TICKS // 100, n).astype(np.int64)
    angle = rng.uniform(-0.3, 0.3, n)
    cal = np.ascontiguousarray(real_calibrations(generation)[0].stacked())
    return imu, P, T_ws, pose, vel, kf_tc, sensor, hit_tc, angle, cal


@pytest.mark.parametrize("generation", [1, 2])
def test_equals_body_points_then_the_sweep_kernel_on_the_usable_hits(generation):
    imu, P, T_ws, pose, vel, kf_tc, sensor, hit_tc, angle, cal = _scene(3 + generation, generation)
    sensor[[2, 9]] = [-1, 24]  # not sensors of the model
    angle[5] = np.nan
    bg, ba = np.array([0.01, -0.02, 0.005]), np.array([0.1, 0.0, -0.05])
    sigma, k = 2e-4, 3.0
    got = linearize_sweep(imu, kf_tc, hit_tc, sensor, angle, 1, P, bg, ba, pose.matrix(), vel, T_ws, cal,
                          generation, sigma, k)
    assert got is not None
    data, se, raw, r, Jx, Jv, n_huber = got
    ok = (sensor >= 0) & (sensor < len(P)) & np.isfinite(angle)
    assert ok.sum() == 11
    np.testing.assert_array_equal(se, sensor[ok])
    dt, body = imu.body_points(kf_tc, hit_tc[ok], P[sensor[ok]], bg, ba)
    np.testing.assert_allclose(data.dt, dt, rtol=0, atol=1e-15)
    np.testing.assert_allclose(data.body, body, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(data.axis, np.ones(11, np.int64))
    ref = SweepData(body, dt, np.ones(11, np.int64), angle[ok], T_ws, cal, generation, sigma, k)
    raw_ref, r_ref, Jx_ref, Jv_ref = ref.linearize(pose.matrix(), vel)
    for a, b in ((raw, raw_ref), (r, r_ref), (Jx, Jx_ref), (Jv, Jv_ref)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    assert Jx.flags.f_contiguous and Jv.flags.f_contiguous
    # random angles are far from the model's: nearly every hit is beyond Huber's k
    assert n_huber == int(np.sum(np.abs(raw_ref) > k * sigma))
    assert n_huber >= 9


def test_no_usable_hit_gives_none():
    imu, P, T_ws, pose, vel, kf_tc, sensor, hit_tc, angle, cal = _scene(9, 2)
    got = linearize_sweep(imu, kf_tc, hit_tc, np.full_like(sensor, -1), angle, 0, P, np.zeros(3), np.zeros(3),
                          pose.matrix(), vel, T_ws, cal, 2, 1e-4, 3.0)
    assert got is None
