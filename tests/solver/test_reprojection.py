"""Pose-chain Jacobians (device pose, station pose, device point) against finite differences."""

import numpy as np
import pytest

from conftest import real_calibrations
from solver.reprojection import predict
from solver.se3 import Transform
from solver.synthetic import look_at, random_device_pose


def _perturbed(T, i, h):
    xi = np.zeros(6)
    xi[i] = h
    return T @ Transform.exp(xi)


@pytest.mark.parametrize("generation", [1, 2])
def test_pose_jacobians_match_finite_differences(generation, tracker_layout):
    pts, _ = tracker_layout
    rng = np.random.default_rng(5 + generation)
    cal = real_calibrations(generation)[0]
    T_ws = look_at([2.0, 1.5, 2.2], [0.0, 0.0, 1.0])
    T_wd = random_device_pose(rng)
    axis = rng.integers(0, 2, len(pts))
    pr = predict(pts, axis, T_wd, T_ws, cal, generation, jacobians=True)
    h = 1e-6
    Jd = np.empty((len(pts), 6))
    Js = np.empty((len(pts), 6))
    for i in range(6):
        Jd[:, i] = (predict(pts, axis, _perturbed(T_wd, i, h), T_ws, cal, generation).angles
                    - predict(pts, axis, _perturbed(T_wd, i, -h), T_ws, cal, generation).angles) / (2 * h)
        Js[:, i] = (predict(pts, axis, T_wd, _perturbed(T_ws, i, h), cal, generation).angles
                    - predict(pts, axis, T_wd, _perturbed(T_ws, i, -h), cal, generation).angles) / (2 * h)
    np.testing.assert_allclose(pr.J_device, Jd, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(pr.J_station, Js, rtol=1e-5, atol=1e-8)
    Jp = np.empty((len(pts), 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        Jp[:, k] = (predict(pts + d, axis, T_wd, T_ws, cal, generation).angles
                    - predict(pts - d, axis, T_wd, T_ws, cal, generation).angles) / (2 * h)
    np.testing.assert_allclose(pr.J_point_device, Jp, rtol=1e-5, atol=1e-8)


def test_libsurvive_reproject_full_vector():
    # ReprojectFull (reproject.c): lh2world = ([1,1,1], q=(0,0,1,0)), obj2world = ([5,5,5], q=(0,1,0,0)),
    # object point (1,1,1), zero calibration -> (1.0303768265243125, pi/4)
    from solver.calibration_model import LighthouseCalibration
    T_ws = Transform.from_quat([0, 0, 1, 0], [1, 1, 1])
    T_wd = Transform.from_quat([0, 1, 0, 0], [5, 5, 5])
    pr = predict([[1, 1, 1], [1, 1, 1]], [0, 1], T_wd, T_ws, LighthouseCalibration.zero(), 1)
    np.testing.assert_allclose(pr.angles, [1.0303768265243125, 0.78539816339744828], atol=1e-14)
