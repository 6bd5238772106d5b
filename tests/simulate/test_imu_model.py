"""The IMU: a noise-free simulated capture's decoded IMU samples integrate back to the true
trajectory (within 1 mm over 1 s), and a resting device reads +1 g up."""

from __future__ import annotations

import numpy as np
import pytest

from solver.se3 import Transform, quat_to_matrix, so3_exp
from survive_py.simulate.imu_model import STANDARD_GRAVITY, true_imu
from survive_py.simulate.trajectory import Static
from survive_py.simulate.truth import read_csv, read_json, truth_paths

from sim_helpers import decode, run_scene


@pytest.fixture(scope="module", params=["lh1-moving", "lh2-moving"])
def moving(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("imu") / f"{request.param}.pcap.gz"
    run_scene(request.param, out, noise=False, duration=4.0)
    return out, decode(out)


def test_noise_free_imu_integrates_to_the_truth(moving):
    out, ev = moving
    csv_path, json_path = truth_paths(out)
    tr = read_csv(csv_path)
    doc = read_json(json_path)
    T_ti = Transform.from_xyz_qwxyz(doc["device"]["T_trackref_imu"])
    imu = ev["imu"]
    tcs = np.array([s.timecode for s in imu])
    row = {int(t): k for k, t in enumerate(tr["timecode"])}
    g = np.array([0.0, 0.0, -STANDARD_GRAVITY])
    errs, moved = [], []
    for start in (0.6, 1.7, 2.8):  # three 1 s windows (the robot one spans moves, stops and ringing)
        i0 = int(np.searchsorted(tcs, tcs[0] + start * 48e6))
        i1 = int(np.searchsorted(tcs, tcs[i0] + 48e6))
        k0 = row[int(tcs[i0])]
        R = quat_to_matrix(tr["q"][k0]) @ T_ti.R  # R_world_imu
        w0 = np.asarray(imu[i0].gyro_rad_s)
        p = tr["p"][k0] + quat_to_matrix(tr["q"][k0]) @ T_ti.t
        v = tr["v"][k0] + R @ np.cross(w0, T_ti.R.T @ (-0.0 * T_ti.t)) + quat_to_matrix(tr["q"][k0]) @ np.cross(
            T_ti.R @ w0, T_ti.t)
        a_prev = R @ (np.asarray(imu[i0].accel_g) * STANDARD_GRAVITY) + g
        for i in range(i0, i1):
            dt = (tcs[i + 1] - tcs[i]) / 48e6
            w = 0.5 * (np.asarray(imu[i].gyro_rad_s) + np.asarray(imu[i + 1].gyro_rad_s))
            R_next = R @ so3_exp(w * dt)
            a_next = R_next @ (np.asarray(imu[i + 1].accel_g) * STANDARD_GRAVITY) + g
            p = p + v * dt + (2 * a_prev + a_next) / 6 * dt * dt
            v = v + 0.5 * (a_prev + a_next) * dt
            R, a_prev = R_next, a_next
        k1 = row[int(tcs[i1])]
        p_true = tr["p"][k1] + quat_to_matrix(tr["q"][k1]) @ T_ti.t
        errs.append(np.linalg.norm(p - p_true))
        # the device really moved in that second (this is no test of a device at rest)
        moved.append(np.linalg.norm(tr["p"][k1] - tr["p"][k0]))
    assert max(errs) < 1e-3, errs
    assert max(moved) > 0.05  # the device really moved (no test of a device at rest)


def test_resting_device_reads_one_g_up():
    R = so3_exp([0.3, -0.2, 1.0])
    st = Static(np.zeros(3), R).state(np.zeros(5))
    T_ti = Transform(so3_exp([0.1, 0.5, -0.2]), np.array([0.01, 0.02, 0.06]))
    acc, gyro = true_imu(st, T_ti)
    assert np.allclose(acc, (R @ T_ti.R).T @ np.array([0, 0, 1.0]), atol=1e-12)
    assert np.allclose(gyro, 0.0)
