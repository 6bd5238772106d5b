"""Sample poses: inside the spherical volume element, deterministic per seed, small moves, large turns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibration.errors import InsufficientDataError, InvalidPoseError
from calibration.sample_poses import SphereSampling, generate_sample_poses, sphere_frame
from solver.se3 import so3_log


def _spherical(p: np.ndarray) -> tuple[float, float, float]:
    r = float(np.linalg.norm(p))
    return r, math.atan2(p[1], p[0]), math.acos(p[2] / r)


def test_positions_lie_in_the_volume_element() -> None:
    s = SphereSampling()
    for T in generate_sample_poses(51, seed=0):
        r, th, ph = _spherical(T.t)
        assert s.r_range_m[0] - 1e-12 <= r <= s.r_range_m[1] + 1e-12
        assert s.theta_range_rad[0] - 1e-12 <= th <= s.theta_range_rad[1] + 1e-12
        assert s.phi_range_rad[0] - 1e-12 <= ph <= s.phi_range_rad[1] + 1e-12


def test_tool_z_is_a_sphere_normal_from_the_orientation_ranges() -> None:
    s = SphereSampling()
    for T in generate_sample_poses(30, seed=1):
        z = T.R[:, 2]
        _, th2, ph2 = _spherical(z)
        assert s.orientation_theta_range_rad[0] - 1e-9 <= th2 <= s.orientation_theta_range_rad[1] + 1e-9
        assert s.orientation_phi_range_rad[0] - 1e-9 <= ph2 <= s.orientation_phi_range_rad[1] + 1e-9
        # with the paper's fixed roll the frame is Rz(th2) Ry(ph2) Rz(-pi/4)
        roll = so3_log(sphere_frame(th2, ph2).T @ T.R)
        assert np.allclose(roll, [0.0, 0.0, -math.pi / 4], atol=1e-9)
        assert np.allclose(T.R.T @ T.R, np.eye(3), atol=1e-12)


def test_inward_flips_the_tool_axis() -> None:
    out = generate_sample_poses(5, seed=2)
    inward = generate_sample_poses(5, seed=2, sampling=SphereSampling(inward=True))
    for a, b in zip(out, inward, strict=True):
        assert np.allclose(a.t, b.t) and np.allclose(a.R[:, 2], -b.R[:, 2])


def test_deterministic_per_seed() -> None:
    a, b, c = (generate_sample_poses(10, seed=s) for s in (5, 5, 6))
    assert all(np.array_equal(x.matrix(), y.matrix()) for x, y in zip(a, b, strict=True))
    assert not np.allclose(a[0].t, c[0].t)


def test_translations_small_rotations_large() -> None:
    poses = generate_sample_poses(51, seed=0)
    d = [poses[i].distance_to(poses[j]) for i in range(51) for j in range(i)]
    a = [poses[i].rotation_angle_to(poses[j]) for i in range(51) for j in range(i)]
    assert max(d) < 0.8  # the volume element spans well under a metre
    assert np.median(a) > math.radians(25)  # typical relative rotation is large
    assert max(a) > math.radians(60)


def test_bad_ranges_and_counts() -> None:
    with pytest.raises(InvalidPoseError):
        SphereSampling(r_range_m=(1.6, 1.4))
    with pytest.raises(InvalidPoseError):
        SphereSampling(r_range_m=(0.0, 1.0))
    with pytest.raises(InsufficientDataError):
        generate_sample_poses(0)
