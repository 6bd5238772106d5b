"""Pose averaging: eigenvector rotation mean (sign-invariant, optimal), position mean, robust variant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from calibration.averaging import average_poses, average_quaternions, robust_average_poses
from calibration.errors import InsufficientDataError, InvalidPoseError
from calibration.synthetic import perturb
from calibration.uncertainty import NoiseModel
from solver.se3 import Transform, matrix_to_quat, quat_multiply, quat_to_matrix, so3_exp


def _noisy_quats(rng: np.random.Generator, q0: np.ndarray, n: int, sigma_rad: float) -> np.ndarray:
    return np.array([quat_multiply(q0, matrix_to_quat(so3_exp(rng.normal(0, sigma_rad, 3)))) for _ in range(n)])


def _angle(qa: np.ndarray, qb: np.ndarray) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(qa @ qb))))


def test_sign_flips_do_not_change_the_mean() -> None:
    rng = np.random.default_rng(1)
    q0 = matrix_to_quat(so3_exp([0.3, -2.0, 0.7]))
    q = _noisy_quats(rng, q0, 50, 0.2)
    flipped = q * rng.choice([-1.0, 1.0], size=(50, 1))
    w = rng.uniform(0.1, 1.0, 50)
    a, b = average_quaternions(q, w), average_quaternions(flipped, w)
    assert np.allclose(a, b, atol=1e-12)
    assert np.any(flipped[:, 0] < 0)  # the test really flipped some


def test_mean_matches_brute_force_optimum() -> None:
    """The eigenvector maximises sum w (q . q_i)^2; a search from many starts finds nothing better."""
    rng = np.random.default_rng(2)
    q = _noisy_quats(rng, matrix_to_quat(so3_exp([1.0, 0.5, -0.2])), 30, 0.6) * rng.choice([-1, 1], (30, 1))
    w = rng.uniform(0.0, 2.0, 30)

    def neg_objective(x: np.ndarray) -> float:
        u = x / np.linalg.norm(x)
        return -float(np.sum(w * (q @ u) ** 2))

    q_eig = average_quaternions(q, w)
    cand = rng.normal(size=(100_000, 4))
    cand /= np.linalg.norm(cand, axis=1, keepdims=True)
    scores = ((cand @ q.T) ** 2) @ w
    starts = cand[np.argsort(scores)[-3:]]
    best = min((minimize(neg_objective, x0, method="Nelder-Mead",
                         options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 3000}) for x0 in starts),
               key=lambda r: r.fun)
    q_bf = best.x / np.linalg.norm(best.x)
    assert neg_objective(q_eig) <= best.fun + 1e-9
    assert _angle(q_eig, q_bf) < 1e-4


def test_weights_pull_the_mean() -> None:
    qa = np.array([1.0, 0.0, 0.0, 0.0])
    qb = matrix_to_quat(so3_exp([0.0, 0.0, 0.4]))
    m = average_quaternions([qa, qb], [3.0, 1.0])
    ang_a, ang_b = _angle(m, qa), _angle(m, qb)
    assert ang_a < ang_b and abs(ang_a + ang_b - 0.4) < 1e-9


def test_average_of_stationary_samples_reduces_noise() -> None:
    """120 samples of a stationary device at 0.3 mm / 0.02 deg per axis: the mean is ~sqrt(120) better."""
    rng = np.random.default_rng(3)
    truth = Transform(so3_exp([0.2, 0.1, -1.0]), np.array([1.0, -0.5, 1.2]))
    noise = NoiseModel(math.radians(0.02), 0.3e-3)
    errs_t, errs_r = [], []
    for _ in range(20):
        mean = average_poses([perturb(truth, noise, rng) for _ in range(120)])
        errs_t.append(mean.distance_to(truth))
        errs_r.append(mean.rotation_angle_to(truth))
    # E|e| for a 3-D Gaussian of per-axis sigma s/sqrt(120) is 1.596 s/sqrt(120)
    expected_t = 1.596 * 0.3e-3 / math.sqrt(120)
    expected_r = 1.596 * math.radians(0.02) / math.sqrt(120)
    assert 0.7 * expected_t < np.mean(errs_t) < 1.3 * expected_t
    assert 0.7 * expected_r < np.mean(errs_r) < 1.3 * expected_r


def test_robust_average_drops_outliers() -> None:
    rng = np.random.default_rng(4)
    truth = Transform(so3_exp([0.0, 0.3, 0.0]), np.array([0.2, 0.3, 0.4]))
    noise = NoiseModel(math.radians(0.02), 0.3e-3)
    samples = [perturb(truth, noise, rng) for _ in range(120)]
    bad = [5, 17, 60, 99]
    for i in bad[:2]:  # position jumps (a reflection, a lost lock) of a few centimetres
        samples[i] = Transform(samples[i].R, samples[i].t + np.array([0.03, -0.02, 0.05]))
    for i in bad[2:]:  # a flipped orientation
        samples[i] = Transform(samples[i].R @ so3_exp([0.0, 0.0, 0.5]), samples[i].t)
    plain = average_poses(samples)
    robust = robust_average_poses(samples)
    assert set(np.flatnonzero(~robust.inliers)) >= set(bad)
    assert robust.n_dropped <= len(bad) + 3
    assert robust.pose.distance_to(truth) < 0.1e-3 < plain.distance_to(truth)
    assert robust.pose.rotation_angle_to(truth) < math.radians(0.01) < plain.rotation_angle_to(truth)


def test_robust_average_keeps_noise_free_samples() -> None:
    T = Transform(so3_exp([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0]))
    res = robust_average_poses([T] * 10)
    assert res.inliers.all()
    assert res.pose.distance_to(T) < 1e-12 and res.pose.rotation_angle_to(T) < 1e-7


def test_bad_input_is_refused() -> None:
    with pytest.raises(InvalidPoseError, match="norm"):
        average_quaternions([[1.0, 0.1, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0]])
    with pytest.raises(InvalidPoseError, match="NaN"):
        average_quaternions([[1.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 0.0]])
    with pytest.raises(InsufficientDataError):
        average_poses([])
    with pytest.raises(InvalidPoseError, match="weights"):
        average_quaternions([[1.0, 0.0, 0.0, 0.0]], [-1.0])
    with pytest.raises(InvalidPoseError, match="SO\\(3\\)"):
        average_poses([Transform(np.diag([1.0, 1.0, -1.0]), np.zeros(3))])


def test_mean_rotation_is_identity_for_symmetric_spread() -> None:
    q = [matrix_to_quat(so3_exp(v)) for v in ([0.3, 0, 0], [-0.3, 0, 0], [0, 0.3, 0], [0, -0.3, 0])]
    assert np.allclose(quat_to_matrix(average_quaternions(q)), np.eye(3), atol=1e-12)
