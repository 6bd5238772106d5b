"""Trajectories: the analytic velocity, acceleration and angular rates are the derivatives of the
pose (checked by central differences)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.se3 import so3_log
from survive_py.simulate.scene import load_scene
from survive_py.simulate.trajectory import build_trajectory

from sim_helpers import SCENES


@pytest.mark.parametrize("scene", ["lh1-static", "lh1-moving", "lh2-moving"])
def test_derivatives(scene):
    sc = load_scene(SCENES / f"{scene}.toml")
    tr = build_trajectory(sc.trajectory, np.random.default_rng(0))
    t = np.linspace(0.3, 8.7, 400)
    h = 1e-5
    s, sp, sm = tr.state(t), tr.state(t + h), tr.state(t - h)
    assert np.allclose((sp.p - sm.p) / (2 * h), s.v, atol=1e-6)
    assert np.allclose((sp.v - sm.v) / (2 * h), s.a, atol=1e-4)
    w_fd = np.array([so3_log(a.T @ b) for a, b in zip(sm.R, sp.R)]) / (2 * h)
    assert np.allclose(w_fd, s.w_body, atol=1e-6)
    assert np.allclose((sp.w_body - sm.w_body) / (2 * h), s.dw_body, atol=1e-4)
    for R in s.R[::50]:
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    if scene != "lh1-static":
        assert np.ptp(s.p, axis=0).max() > 0.05  # it moves
