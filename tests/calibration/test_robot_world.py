"""AX = YB: exactness, the paper protocol against OpenCV, uncertainty, degenerate motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibration.cell import estimate_cell_transform
from calibration.errors import DegenerateMotionError, InsufficientDataError
from calibration.opencv_handeye import (
    HAND_EYE_METHODS,
    ROBOT_WORLD_METHODS,
    opencv_hand_eye,
    opencv_robot_world,
)
from calibration.robot_world import closed_form_ax_yb, solve_ax_yb
from calibration.synthetic import SyntheticCell, pose_error, simulate_cell
from solver.se3 import Transform, so3_exp


def test_noise_free_data_gives_x_and_y_exactly(exact_cell: SyntheticCell) -> None:
    c = exact_cell
    res = solve_ax_yb(c.T_base_tool, c.T_world_tracker)
    for X, Y in (res.closed_form, (res.T_tool_tracker, res.T_base_world)):
        assert max(pose_error(X, c.T_tool_tracker)) < 1e-9
        assert max(pose_error(Y, c.T_base_world)) < 1e-9
    assert res.position_residual_rms_m < 1e-9


def test_equation_convention(paper_cell: SyntheticCell) -> None:
    """T_base_tool(i) X = Y T_world_tracker(i) to within the per-stop noise."""
    c = paper_cell
    res = solve_ax_yb(c.T_base_tool, c.T_world_tracker)
    for A, B in zip(c.T_base_tool, c.T_world_tracker, strict=True):
        lhs, rhs = A @ res.T_tool_tracker, res.T_base_world @ B
        assert lhs.distance_to(rhs) < 2e-3 and lhs.rotation_angle_to(rhs) < math.radians(0.1)
    assert 0.1e-3 < res.position_residual_rms_m < 0.6e-3
    # the per-stop noise the residuals imply is the simulated 0.3 mm / 0.02 deg (RMS over 3 axes)
    assert res.noise.sigma_translation_m * math.sqrt(3) == pytest.approx(0.3e-3, rel=0.2)
    assert math.degrees(res.noise.sigma_rotation_rad) * math.sqrt(3) == pytest.approx(0.02, rel=0.2)


N_SEEDS = 40


@pytest.fixture(scope="module")
def comparison() -> dict[str, np.ndarray]:
    """Mean errors over N_SEEDS paper-protocol runs: [X mm, X deg, Y mm, Y deg] per method."""
    errs: dict[str, list[list[float]]] = {}

    def add(name: str, X: Transform, Y: Transform, c: SyntheticCell) -> None:
        ex, ey = pose_error(X, c.T_tool_tracker), pose_error(Y, c.T_base_world)
        errs.setdefault(name, []).append([ex[0] * 1e3, math.degrees(ex[1]), ey[0] * 1e3, math.degrees(ey[1])])

    for seed in range(N_SEEDS):
        c = simulate_cell(n_stops=51, seed=seed)
        A, B = c.T_base_tool, c.T_world_tracker
        for m in HAND_EYE_METHODS:
            X = opencv_hand_eye(A, B, m)
            add(f"cv {m}", X, estimate_cell_transform(A, B, X, robust=False).T_base_world, c)
        for m in ROBOT_WORLD_METHODS:
            add(f"cv {m}", *opencv_robot_world(A, B, m), c)
        res = solve_ax_yb(A, B)
        add("survive-py", res.T_tool_tracker, res.T_base_world, c)
    return {k: np.mean(v, axis=0) for k, v in errs.items()}


def test_opencv_wrappers_recover_the_truth(comparison: dict[str, np.ndarray]) -> None:
    """Guard the frame conversions: OpenCV's good methods land within a millimetre."""
    for m in ("cv TSAI", "cv PARK", "cv DANIILIDIS", "cv SHAH"):
        assert comparison[m][0] < 0.3 and comparison[m][2] < 1.0, (m, comparison[m])


def test_at_least_as_good_as_the_best_opencv_method(comparison: dict[str, np.ndarray]) -> None:
    """Averaged over the seeds, survive-py's X (translation and rotation) and Y (translation) errors
    are no larger than those of the best of OpenCV's seven methods for each measure."""
    ours = comparison["survive-py"]
    cv = {k: v for k, v in comparison.items() if k.startswith("cv ")}
    for col, what in ((0, "X mm"), (1, "X deg"), (2, "Y mm"), (3, "Y deg")):
        best = min(cv, key=lambda k: cv[k][col])
        assert ours[col] <= cv[best][col], f"{what}: survive-py {ours[col]:.5f} > {best} {cv[best][col]:.5f}"
    # and the absolute level of the anchors (OpenCV: X ~0.07 mm / 0.007 deg, Y ~0.2 mm)
    assert ours[0] < 0.12 and ours[1] < 0.008 and ours[2] < 0.3


def test_reported_uncertainty_matches_actual_errors() -> None:
    z = []
    for seed in range(30):
        c = simulate_cell(n_stops=20, seed=200 + seed)
        res = solve_ax_yb(c.T_base_tool, c.T_world_tracker)
        dX = (c.T_tool_tracker.inverse() @ res.T_tool_tracker).log()
        dY = (c.T_base_world.inverse() @ res.T_base_world).log()
        sig = np.sqrt(np.diag(res.covariance))
        z.extend(np.concatenate([dX, dY]) / sig)
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.75 < rms < 1.3, rms


def test_degenerate_and_short_input_is_refused() -> None:
    X = Transform(so3_exp([0.1, 0.2, 0.3]), np.array([0.05, 0.0, 0.2]))
    Y = Transform(so3_exp([0.0, 0.0, 1.0]), np.array([1.0, 2.0, 0.0]))
    A = [Transform(so3_exp([a, 0.0, 0.0]), np.array([0.5, 0.2 * a, 1.0])) for a in np.linspace(-1, 1, 6)]
    B = [Y.inverse() @ a @ X for a in A]
    with pytest.raises(DegenerateMotionError, match="parallel"):
        solve_ax_yb(A, B)
    with pytest.raises(InsufficientDataError):
        solve_ax_yb(A[:2], B[:2])


def test_closed_form_is_close_on_noisy_data(paper_cell: SyntheticCell) -> None:
    X, Y = closed_form_ax_yb(paper_cell.T_base_tool, paper_cell.T_world_tracker)
    assert pose_error(X, paper_cell.T_tool_tracker)[0] < 1e-3
    assert pose_error(Y, paper_cell.T_base_world)[0] < 3e-3


def _tangent_error(estimate: Transform, truth: Transform) -> np.ndarray:
    """``xi`` with ``truth = estimate Exp(xi)`` (the covariance's right perturbation)."""
    return (estimate.inverse() @ truth).log()


def test_weighted_estimator_is_consistent() -> None:
    """Per-stop covariances (known up to one scale) and a robot's repeatability: the scale is found,
    the normalised residuals and the normalised errors of (X, Y) against their covariance are ~1."""
    from calibration.synthetic import simulate_weighted_cell
    from calibration.uncertainty import NoiseModel

    robot = NoiseModel(math.radians(0.01) / math.sqrt(3), 0.1e-3 / math.sqrt(3))
    nees, nres, scales = [], [], []
    for seed in range(30):
        c = simulate_weighted_cell(51, seed, robot_noise=robot)
        assert c.stop_covariances is not None
        r = solve_ax_yb(c.T_base_tool, c.T_world_tracker, stop_covariances=7.0 * c.stop_covariances,
                        robot_noise=robot)
        assert r.covariance is not None and r.normalized_residuals is not None and r.stop_covariance_scale
        e = np.concatenate([_tangent_error(r.T_tool_tracker, c.T_tool_tracker),
                            _tangent_error(r.T_base_world, c.T_base_world)])
        nees.append(float(e @ np.linalg.solve(r.covariance, e)) / 12.0)
        nres.append(float(np.mean(r.normalized_residuals ** 2)))
        scales.append(r.stop_covariance_scale)
    assert 0.75 < np.mean(nees) < 1.3
    assert 0.9 < np.mean(nres) < 1.05  # 6N - 12 degrees of freedom over 6N residuals
    assert abs(np.median(scales) * 7.0 - 1.0) < 0.1  # the stated covariances' level, recovered


def test_weighting_beats_equal_weights_and_opencv_on_uneven_stops() -> None:
    """Where stops differ in noise (and the robot has its own), the weighted solve is the most accurate."""
    from calibration.synthetic import simulate_weighted_cell
    from calibration.uncertainty import NoiseModel

    robot = NoiseModel(math.radians(0.01) / math.sqrt(3), 0.1e-3 / math.sqrt(3))
    err = {"weighted": [], "equal": [], "opencv": []}
    for seed in range(20):
        c = simulate_weighted_cell(51, 100 + seed, robot_noise=robot)
        A, B = c.T_base_tool, c.T_world_tracker
        w = solve_ax_yb(A, B, stop_covariances=c.stop_covariances, robot_noise=robot)
        q = solve_ax_yb(A, B)
        X = opencv_hand_eye(A, B, "DANIILIDIS")
        for k, (Xe, Ye) in (("weighted", (w.T_tool_tracker, w.T_base_world)), ("equal", (q.T_tool_tracker, q.T_base_world)),
                            ("opencv", (X, estimate_cell_transform(A, B, X, robust=False).T_base_world))):
            err[k].append([*pose_error(Xe, c.T_tool_tracker), *pose_error(Ye, c.T_base_world)])
    m = {k: np.mean(v, axis=0) for k, v in err.items()}
    assert np.all(m["weighted"] < 0.8 * m["equal"])
    assert np.all(m["weighted"] < 0.8 * m["opencv"])
