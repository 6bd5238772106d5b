"""AX = XB: closed form, refinement, degenerate motion, uncertainty."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibration.errors import DegenerateMotionError, InsufficientDataError, InvalidPoseError
from calibration.handeye import park_martin, solve_ax_xb
from calibration.motion import axis_spread_rad, relative_motions
from calibration.synthetic import SyntheticCell, pose_error, simulate_cell
from solver.se3 import Transform, so3_exp


def test_noise_free_data_gives_x_exactly(exact_cell: SyntheticCell) -> None:
    c = exact_cell
    for pairs in ("all", "consecutive"):
        res = solve_ax_xb(c.T_base_tool, c.T_world_tracker, pairs=pairs)
        for X in (res.T_tool_tracker, res.closed_form):
            t_err, r_err = pose_error(X, c.T_tool_tracker)
            assert t_err < 1e-9 and r_err < 1e-9


def test_park_martin_alone_is_exact_on_three_stops() -> None:
    c = simulate_cell(n_stops=3, seed=7, tracker_noise=None)
    X = park_martin(relative_motions(c.T_base_tool, c.T_world_tracker, "all"))
    t_err, r_err = pose_error(X, c.T_tool_tracker)
    assert t_err < 1e-9 and r_err < 1e-9


def test_paper_protocol_accuracy(paper_cell: SyntheticCell) -> None:
    """51 stops, 0.3 mm / 0.02 deg per stop: X to well under a millimetre and a hundredth of a degree."""
    res = solve_ax_xb(paper_cell.T_base_tool, paper_cell.T_world_tracker)
    t_err, r_err = pose_error(res.T_tool_tracker, paper_cell.T_tool_tracker)
    assert t_err < 0.25e-3
    assert r_err < math.radians(0.015)
    assert res.n_pairs == 51 * 50 // 2


def test_refinement_beats_closed_form_with_few_pairs() -> None:
    """8 stops, 7 consecutive pairs, 16 seeds: the SE(3) refinement has the lower mean error."""
    e_ref, e_cf = [], []
    for seed in range(16):
        c = simulate_cell(n_stops=8, seed=seed)
        res = solve_ax_xb(c.T_base_tool, c.T_world_tracker, pairs="consecutive", uncertainty=False)
        assert res.n_pairs == 7
        e_ref.append(pose_error(res.T_tool_tracker, c.T_tool_tracker))
        e_cf.append(pose_error(res.closed_form, c.T_tool_tracker))
    ref, cf = np.mean(e_ref, axis=0), np.mean(e_cf, axis=0)
    assert ref[0] < 0.9 * cf[0], (ref, cf)  # translation: clearly better
    assert ref[1] < cf[1], (ref, cf)  # rotation: better


def test_reported_uncertainty_matches_actual_errors() -> None:
    """Over 12 seeds the errors of X, divided by the reported sigmas, have an RMS near 1."""
    z = []
    for seed in range(12):
        c = simulate_cell(n_stops=25, seed=100 + seed)
        res = solve_ax_xb(c.T_base_tool, c.T_world_tracker, pairs="all")
        assert res.covariance is not None
        d = (c.T_tool_tracker.inverse() @ res.T_tool_tracker).log()  # error in the X frame
        sig = np.concatenate([res.covariance.sigma_rotation_rad, res.covariance.sigma_translation_m])
        z.extend(d / sig)
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.6 < rms < 1.5, rms


def test_parallel_rotation_axes_are_refused() -> None:
    """Stops that only turn about the tool's z axis leave X's z offset unobservable."""
    X = Transform(so3_exp([0.1, 0.2, 0.3]), np.array([0.05, 0.0, 0.2]))
    Y = Transform(so3_exp([0.0, 0.0, 1.0]), np.array([1.0, 2.0, 0.0]))
    A = [Transform(so3_exp([0.0, 0.0, a]), np.array([0.5 + 0.1 * a, 0.2, 1.0])) for a in np.linspace(-1, 1, 8)]
    B = [Y.inverse() @ a @ X for a in A]
    with pytest.raises(DegenerateMotionError, match="parallel"):
        solve_ax_xb(A, B)
    with pytest.raises(DegenerateMotionError):
        solve_ax_xb(A, B, pairs="consecutive")


def test_pure_translations_are_refused() -> None:
    A = [Transform(np.eye(3), np.array([0.1 * i, 0.0, 1.0])) for i in range(5)]
    with pytest.raises(DegenerateMotionError, match="rotate"):
        solve_ax_xb(A, A)


def test_too_few_stops_and_bad_poses() -> None:
    c = simulate_cell(n_stops=5, seed=1)
    with pytest.raises(InsufficientDataError):
        solve_ax_xb(c.T_base_tool[:2], c.T_world_tracker[:2])
    with pytest.raises(InsufficientDataError, match="one entry per stop"):
        solve_ax_xb(c.T_base_tool, c.T_world_tracker[:4])
    bad = list(c.T_world_tracker)
    bad[2] = Transform(bad[2].R, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(InvalidPoseError, match="NaN"):
        solve_ax_xb(c.T_base_tool, bad)


def test_axis_spread_is_the_angle_between_two_axes() -> None:
    w = np.array([[0.5, 0.0, 0.0], [0.0, 0.3 * math.sin(0.4), 0.3 * math.cos(0.4)]])
    w[1] = 0.3 * np.array([math.cos(0.4), math.sin(0.4), 0.0])
    assert axis_spread_rad(w) == pytest.approx(0.4, abs=1e-9)
