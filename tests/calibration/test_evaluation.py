"""Cell evaluation over the paper's lattice: per-axis statistics and the histogram PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibration.errors import InvalidPoseError
from calibration.evaluation import evaluate_cell, lattice_points, lattice_tool_poses, plot_error_histogram
from calibration.synthetic import DEFAULT_T_BASE_WORLD, DEFAULT_T_TOOL_TRACKER
from solver.se3 import Transform


def test_paper_lattice() -> None:
    p = lattice_points(center_m=(0.0, 0.0, 1.0))
    assert p.shape == (84, 3)
    assert np.allclose(p.min(axis=0), [-0.5, -1.5, 0.5]) and np.allclose(p.max(axis=0), [0.5, 1.5, 1.5])
    assert [len(np.unique(np.round(p[:, k], 9))) for k in range(3)] == [4, 7, 3]
    with pytest.raises(InvalidPoseError):
        lattice_points(counts=(0, 2, 2))


def test_known_errors_give_known_statistics(tmp_path: Path) -> None:
    """Measurements offset by a known per-stop error vector: the statistics are those of that vector."""
    X, Y = DEFAULT_T_TOOL_TRACKER, DEFAULT_T_BASE_WORLD
    pts = lattice_points(center_m=(0.8, 0.0, 1.0))
    A = lattice_tool_poses(pts, (0.0, 1.0, 0.0, 0.0), X)
    for a, p in zip(A, pts, strict=True):  # the targets put the tracker on the lattice
        assert np.allclose((a @ X).t, p)
    rng = np.random.default_rng(0)
    e = rng.normal(0.0, [2e-3, 5e-3, 1e-3], size=(len(A), 3)) + [1e-3, 0.0, -0.5e-3]
    B = [Y.inverse() @ Transform(np.eye(3), ei) @ a @ X for a, ei in zip(A, e, strict=True)]
    ev = evaluate_cell(A, B, X, Y)
    assert np.allclose(ev.errors_m, e, atol=1e-12)
    assert np.allclose(ev.mean_m, e.mean(axis=0)) and np.allclose(ev.std_m, e.std(axis=0, ddof=1))
    assert np.allclose(ev.max_abs_m, np.abs(e).max(axis=0))
    assert np.all(ev.rotation_errors_rad < 1e-9)
    png = plot_error_histogram(ev, tmp_path / "hist.png")
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    d = ev.as_dict()
    assert d["n"] == 84 and d["max_abs_m"] == pytest.approx(list(np.abs(e).max(axis=0)))
