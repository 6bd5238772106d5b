"""Relative motions between robot stops, and the check that they constrain hand-eye calibration.

For stops ``i, j`` with tool poses ``A_i = T_base_tool(i)`` and tracker poses ``B_i = T_world_tracker(i)``,
the motions ``A_ij = A_i^-1 A_j`` (tool frame i <- tool frame j) and ``B_ij = B_i^-1 B_j`` satisfy
``A_ij X = X B_ij`` with ``X = T_tool_tracker``.

Hand-eye calibration needs rotations about at least two non-parallel axes: with a single axis the
translation of ``X`` along it (and the rotation about it, for one motion) is unobservable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from calibration.errors import DegenerateMotionError, InsufficientDataError
from calibration.pose_arrays import compose, invert, stack
from solver.se3 import ArrayF, Transform, so3_log_batch

PairMode = Literal["all", "consecutive"]

#: Motions rotating less than this (radians) carry no axis information and are ignored by the check.
MIN_MOTION_ANGLE_RAD = math.radians(1.0)
#: Smallest accepted spread of the rotation axes (radians); see ``axis_spread_rad``.
MIN_AXIS_SPREAD_RAD = math.radians(2.0)


def pair_indices(n: int, mode: PairMode) -> tuple[ArrayF, ArrayF]:
    """Index arrays ``(i, j)`` of motion pairs: ``consecutive`` (i, i+1) or ``all`` (every i < j)."""
    if mode == "consecutive":
        i = np.arange(n - 1)
        return i, i + 1
    if mode == "all":
        i, j = np.triu_indices(n, k=1)
        return i, j
    raise ValueError(f"pair mode must be 'all' or 'consecutive', got {mode!r}")


@dataclass(frozen=True)
class Motions:
    """Stacked relative motions ``A_ij`` (tool) and ``B_ij`` (tracker) and the stop indices they join."""

    RA: ArrayF
    tA: ArrayF
    RB: ArrayF
    tB: ArrayF
    i: ArrayF
    j: ArrayF

    def __len__(self) -> int:
        return int(self.RA.shape[0])


def relative_motions(
    T_base_tool: Sequence[Transform], T_world_tracker: Sequence[Transform], mode: PairMode = "all"
) -> Motions:
    """Motions between stops (``A_ij = A_i^-1 A_j``, ``B_ij = B_i^-1 B_j``) for the chosen pairs."""
    RA, tA = stack(T_base_tool)
    RB, tB = stack(T_world_tracker)
    i, j = pair_indices(len(RA), mode)
    RAi, tAi = invert(RA[i], tA[i])
    RBi, tBi = invert(RB[i], tB[i])
    RAij, tAij = compose(RAi, tAi, RA[j], tA[j])
    RBij, tBij = compose(RBi, tBi, RB[j], tB[j])
    return Motions(RAij, tAij, RBij, tBij, i, j)


def axis_spread_rad(rotation_vectors: ArrayF, min_angle_rad: float = MIN_MOTION_ANGLE_RAD) -> float:
    """How far from parallel the rotation axes are, as an angle in [0, pi/2] (radians).

    With the unit axes ``a_k`` of the motions rotating at least ``min_angle_rad``, and ``l1 >= l2`` the
    two largest eigenvalues of ``sum a_k a_k^T`` (sign-invariant), the spread is ``2 atan(sqrt(l2/l1))``:
    exactly the angle between the axes when there are two, 0 when all are parallel.
    """
    w = np.asarray(rotation_vectors, dtype=float).reshape(-1, 3)
    ang = np.linalg.norm(w, axis=1)
    keep = ang >= min_angle_rad
    if np.count_nonzero(keep) < 2:
        return 0.0
    a = w[keep] / ang[keep, None]
    lam = np.linalg.eigvalsh(a.T @ a)  # ascending
    return float(2.0 * math.atan(math.sqrt(max(lam[1], 0.0) / lam[2])))


def check_motion(
    RA_relative: ArrayF,
    what: str = "tool motions",
    min_spread_rad: float = MIN_AXIS_SPREAD_RAD,
    min_angle_rad: float = MIN_MOTION_ANGLE_RAD,
) -> float:
    """Raise ``DegenerateMotionError`` unless the relative rotations turn about non-parallel axes.

    Returns the axis spread (radians).
    """
    w = so3_log_batch(RA_relative)
    ang = np.linalg.norm(w, axis=1)
    n_rot = int(np.count_nonzero(ang >= min_angle_rad))
    if n_rot < 2:
        raise DegenerateMotionError(
            f"{what}: only {n_rot} motion(s) rotate by {math.degrees(min_angle_rad):.1f} deg or more; "
            "hand-eye calibration needs at least two rotations about non-parallel axes"
        )
    spread = axis_spread_rad(w, min_angle_rad)
    if spread < min_spread_rad:
        raise DegenerateMotionError(
            f"{what}: the rotation axes are (nearly) parallel (spread {math.degrees(spread):.3f} deg < "
            f"{math.degrees(min_spread_rad):.1f} deg); the offset along that axis is unobservable. "
            "Add stops that rotate the tool about a different axis."
        )
    return spread


def require_stops(n: int, minimum: int, what: str) -> None:
    if n < minimum:
        raise InsufficientDataError(f"{what}: need at least {minimum} robot stops, got {n}")
