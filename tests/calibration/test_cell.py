"""Cell transform: per-stop estimates, robust average, streaming into the cell frame."""

from __future__ import annotations

import numpy as np

from calibration.cell import cell_transforms, estimate_cell_transform, stop_residuals, to_cell_frame
from calibration.synthetic import SyntheticCell, pose_error
from solver.se3 import Transform, so3_exp


def test_per_stop_transforms_equal_y_without_noise(exact_cell: SyntheticCell) -> None:
    c = exact_cell
    for Y in cell_transforms(c.T_base_tool, c.T_world_tracker, c.T_tool_tracker):
        assert max(pose_error(Y, c.T_base_world)) < 1e-12
    assert np.abs(stop_residuals(c.T_base_tool, c.T_world_tracker, c.T_tool_tracker, c.T_base_world)).max() < 1e-12


def test_average_with_true_x_and_an_outlier_stop(paper_cell: SyntheticCell) -> None:
    c = paper_cell
    B = list(c.T_world_tracker)
    B[7] = Transform(B[7].R, B[7].t + np.array([0.0, 0.04, 0.0]))  # one stop read 4 cm off
    plain = estimate_cell_transform(c.T_base_tool, B, c.T_tool_tracker, robust=False)
    robust = estimate_cell_transform(c.T_base_tool, B, c.T_tool_tracker)
    assert not robust.inliers[7] and robust.inliers.sum() >= 45
    assert pose_error(robust.T_base_world, c.T_base_world)[0] < 0.3e-3 < pose_error(plain.T_base_world, c.T_base_world)[0]


def test_streaming_maps_tracked_poses_into_the_cell(paper_cell: SyntheticCell) -> None:
    c = paper_cell
    cal = estimate_cell_transform(c.T_base_tool, c.T_world_tracker, c.T_tool_tracker)
    device = [Transform(so3_exp([0.1 * k, 0.0, 0.2]), np.array([0.5, 0.1 * k, 1.0])) for k in range(4)]
    out = list(to_cell_frame(cal.T_base_world, iter(device)))
    for T_w, T_b in zip(device, out, strict=True):
        truth = c.T_base_world @ T_w
        assert T_b.distance_to(truth) < 1e-3  # within the calibration's accuracy
        assert np.allclose(cal.to_cell(T_w).matrix(), T_b.matrix())
