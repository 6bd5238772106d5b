"""Pivot calibration of a probe tip and probe-tip points."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.errors import DegenerateMotionError, InsufficientDataError
from calibration.probe import pivot_calibration, tip_points
from solver.se3 import Transform, so3_exp

TIP = np.array([0.012, -0.004, 0.145])
PIVOT = np.array([0.8, -0.3, 0.9])


def _pivot_poses(rng: np.random.Generator, n: int, noise_m: float = 0.0, tilt: float = 0.5) -> list[Transform]:
    poses = []
    for _ in range(n):
        R = so3_exp(rng.normal(0.0, tilt, 3)) @ so3_exp([3.0, 0.0, 0.0])
        poses.append(Transform(R, PIVOT - R @ TIP + rng.normal(0.0, noise_m, 3)))
    return poses


def test_exact_with_four_poses() -> None:
    res = pivot_calibration(_pivot_poses(np.random.default_rng(0), 4))
    assert np.allclose(res.tip_offset_m, TIP, atol=1e-10) and np.allclose(res.pivot_point_m, PIVOT, atol=1e-10)
    assert res.residual_rms_m < 1e-10


def test_noisy_poses_give_the_tip_within_its_sigma() -> None:
    rng = np.random.default_rng(1)
    res = pivot_calibration(_pivot_poses(rng, 40, noise_m=0.2e-3))
    err = res.tip_offset_m - TIP
    assert np.linalg.norm(err) < 0.3e-3
    assert np.all(np.abs(err) < 4 * res.sigma_tip_m)
    assert 0.1e-3 < res.residual_rms_m < 0.6e-3
    pts = tip_points(_pivot_poses(rng, 5), res.tip_offset_m)
    assert np.abs(pts - PIVOT).max() < 0.5e-3


def test_too_few_or_degenerate_poses() -> None:
    with pytest.raises(InsufficientDataError):
        pivot_calibration(_pivot_poses(np.random.default_rng(2), 3))
    one_axis = [Transform(so3_exp([0.0, 0.0, a]), PIVOT - so3_exp([0.0, 0.0, a]) @ TIP) for a in np.linspace(0, 2, 6)]
    with pytest.raises(DegenerateMotionError):
        pivot_calibration(one_axis)
