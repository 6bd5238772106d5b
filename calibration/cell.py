"""The tracking-frame-to-cell transform, and streaming tracked poses into the cell frame.

The cell frame is the robot base frame. With ``X = T_tool_tracker`` known, every robot stop ``i`` gives
one estimate ``Y_i = T_base_tool(i) X T_world_tracker(i)^-1`` of ``Y = T_base_world`` (the tracking
world's pose in the cell); their (robust) average is the calibration. A tracked pose then maps as
``T_base_device = Y T_world_device``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calibration.averaging import average_poses, robust_average_poses
from calibration.pose_arrays import compose, invert, stack, unstack
from calibration.validation import check_same_length, check_transforms
from solver.se3 import ArrayF, Transform, se3_log_batch


def cell_transforms(
    T_base_tool: Sequence[Transform], T_world_tracker: Sequence[Transform], T_tool_tracker: Transform
) -> list[Transform]:
    """Per-stop estimates ``T_base_world(i) = T_base_tool(i) T_tool_tracker T_world_tracker(i)^-1``."""
    A = check_transforms(T_base_tool, "T_base_tool")
    B = check_transforms(T_world_tracker, "T_world_tracker")
    check_same_length(A, B, "T_base_tool", "T_world_tracker")
    RA, tA = stack(A)
    RB, tB = stack(B)
    RAX, tAX = compose(RA, tA, T_tool_tracker.R, T_tool_tracker.t)
    RBi, tBi = invert(RB, tB)
    return unstack(*compose(RAX, tAX, RBi, tBi))


def stop_residuals(
    T_base_tool: Sequence[Transform],
    T_world_tracker: Sequence[Transform],
    T_tool_tracker: Transform,
    T_base_world: Transform,
) -> ArrayF:
    """``log(B_i^-1 Y^-1 A_i X)`` per stop, ``(N, 6)`` ``[omega rad, v m]``: the tracker-frame error of
    the measured tracker pose against the one predicted through the robot (zero when AX = YB holds)."""
    RA, tA = stack(T_base_tool)
    RB, tB = stack(T_world_tracker)
    return stop_residuals_arrays(RA, tA, RB, tB, T_tool_tracker, T_base_world)


def stop_residuals_arrays(
    RA: ArrayF, tA: ArrayF, RB: ArrayF, tB: ArrayF, T_tool_tracker: Transform, T_base_world: Transform
) -> ArrayF:
    """``stop_residuals`` on stacked ``T_base_tool`` (RA, tA) and ``T_world_tracker`` (RB, tB) arrays."""
    Yi = T_base_world.inverse()
    R1, t1 = compose(Yi.R, Yi.t, RA, tA)
    R2, t2 = compose(R1, t1, T_tool_tracker.R, T_tool_tracker.t)
    RBi, tBi = invert(RB, tB)
    return se3_log_batch(*compose(RBi, tBi, R2, t2))


@dataclass(frozen=True)
class CellCalibration:
    """``T_base_world`` (tracking world in the cell / robot base frame), its per-stop estimates, and
    which of them the average kept."""

    T_base_world: Transform
    per_stop: list[Transform]
    inliers: npt.NDArray[np.bool_]

    def to_cell(self, T_world_device: Transform) -> Transform:
        """``T_base_device`` of a tracked pose."""
        return self.T_base_world @ T_world_device


def estimate_cell_transform(
    T_base_tool: Sequence[Transform],
    T_world_tracker: Sequence[Transform],
    T_tool_tracker: Transform,
    robust: bool = True,
) -> CellCalibration:
    """Average of the per-stop ``T_base_world`` estimates (outliers dropped if ``robust``)."""
    per_stop = cell_transforms(T_base_tool, T_world_tracker, T_tool_tracker)
    if robust:
        res = robust_average_poses(per_stop)
        return CellCalibration(res.pose, per_stop, res.inliers)
    return CellCalibration(average_poses(per_stop), per_stop, np.ones(len(per_stop), dtype=bool))


def to_cell_frame(T_base_world: Transform, T_world_device: Iterable[Transform]) -> Iterator[Transform]:
    """Stream tracked poses ``T_world_device`` into the cell frame: yields ``T_base_device``."""
    for T in T_world_device:
        yield T_base_world @ T
