"""The vectorised SE(3) helpers added to solver/se3.py for calibration agree with the scalar ones."""

from __future__ import annotations

import math

import numpy as np

from solver.se3 import (
    Transform,
    matrix_to_quat,
    matrix_to_quat_batch,
    se3_adjoint_batch,
    se3_log_batch,
    so3_exp,
    so3_exp_batch,
    so3_log,
    so3_log_batch,
)


def _rotvecs(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    w = rng.normal(size=(n, 3))
    w *= (rng.uniform(0.0, math.pi, n) / np.linalg.norm(w, axis=1))[:, None]
    w[:3] *= 1e-9  # near identity
    w[3] = [0.0, 0.0, math.pi - 1e-7]  # near pi
    return w


def test_exp_log_quat_match_scalar_versions() -> None:
    w = _rotvecs(300)
    R = so3_exp_batch(w)
    for i in range(len(w)):
        assert np.allclose(R[i], so3_exp(w[i]), atol=1e-14)
        assert np.allclose(matrix_to_quat_batch(R[i : i + 1])[0], matrix_to_quat(R[i]), atol=1e-12)
        assert np.allclose(so3_log_batch(R[i : i + 1])[0], so3_log(R[i]), atol=1e-9)
    assert np.allclose(so3_log_batch(R), w, atol=1e-8)


def test_se3_log_and_adjoint() -> None:
    rng = np.random.default_rng(1)
    w = _rotvecs(100)
    R, t = so3_exp_batch(w), rng.normal(size=(100, 3))
    xi = se3_log_batch(R, t)
    Ad = se3_adjoint_batch(R, t)
    d = rng.normal(size=6) * 1e-4
    for i in range(100):
        T = Transform(R[i], t[i])
        assert np.allclose(xi[i], T.log(), atol=1e-9)
        assert np.allclose((T @ Transform.exp(d) @ T.inverse()).log(), Ad[i] @ d, atol=1e-10)
