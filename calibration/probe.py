"""Tracked probe: tip offset by pivot calibration, and probe-tip points.

Pivot calibration: the probe (a tracker with a rigid pointed tip) is rotated about its tip held fixed in
a divot, giving poses ``T_world_probe(i)``. The unknown tip offset ``p_tip`` (probe frame, metres) and
pivot point ``p_pivot`` (world frame) satisfy ``R_i p_tip + t_i = p_pivot`` for every pose, a linear
least-squares problem ``[R_i  -I] [p_tip; p_pivot] = -t_i`` with at least 4 poses rotating about two or
more axes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calibration.errors import DegenerateMotionError, InsufficientDataError
from calibration.pose_arrays import stack
from calibration.validation import check_finite, check_transforms
from solver.se3 import ArrayF, Transform

MIN_PIVOT_POSES = 4
#: Smallest accepted rotation spread (radians) of the pivot poses about their least-rotated axis.
MIN_PIVOT_SPREAD_RAD = math.radians(5.0)


@dataclass(frozen=True)
class PivotCalibration:
    """Tip offset in the probe frame and pivot point in the world frame (metres), with residuals.

    ``residuals_m`` are the distances of each pose's predicted tip from the pivot point;
    ``sigma_tip_m`` the 1-sigma of the tip offset per axis from the least-squares covariance.
    """

    tip_offset_m: ArrayF
    pivot_point_m: ArrayF
    residuals_m: ArrayF
    sigma_tip_m: ArrayF

    @property
    def residual_rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m**2)))


def pivot_calibration(
    T_world_probe: Sequence[Transform], min_spread_rad: float = MIN_PIVOT_SPREAD_RAD
) -> PivotCalibration:
    """Least-squares tip offset from poses rotating about a fixed tip.

    Raises ``InsufficientDataError`` below 4 poses and ``DegenerateMotionError`` when the rotations do
    not span two axes (the tip offset along a single rotation axis is unobservable).
    """
    poses = check_transforms(T_world_probe, "T_world_probe", minimum=1)
    if len(poses) < MIN_PIVOT_POSES:
        raise InsufficientDataError(f"pivot calibration needs at least {MIN_PIVOT_POSES} poses, got {len(poses)}")
    R, t = stack(poses)
    n = len(poses)
    # Observability of p_tip: eliminate the pivot point by centring the rotations.
    Rc = (R - R.mean(axis=0)).reshape(-1, 3)
    spread = float(np.sqrt(np.linalg.eigvalsh(Rc.T @ Rc / n)[0]))
    if spread < min_spread_rad:
        raise DegenerateMotionError(
            f"pivot poses rotate too little or about one axis only (spread {math.degrees(spread):.2f} deg < "
            f"{math.degrees(min_spread_rad):.1f} deg); tilt the probe about its tip in two directions"
        )
    M = np.concatenate([R, -np.broadcast_to(np.eye(3), R.shape)], axis=2).reshape(3 * n, 6)
    sol, *_ = np.linalg.lstsq(M, -t.reshape(-1), rcond=None)
    tip, pivot = sol[:3], sol[3:]
    res_vec = (R @ tip + t - pivot)
    residuals = np.linalg.norm(res_vec, axis=1)
    dof = max(3 * n - 6, 1)
    s2 = float(np.sum(res_vec**2)) / dof
    cov = s2 * np.linalg.pinv(M.T @ M)
    return PivotCalibration(tip, pivot, residuals, np.sqrt(np.maximum(np.diag(cov)[:3], 0.0)))


def tip_points(T_world_probe: Sequence[Transform], tip_offset_m: npt.ArrayLike) -> ArrayF:
    """World positions ``(N, 3)`` (metres) of the probe tip at each pose."""
    poses = check_transforms(T_world_probe, "T_world_probe", minimum=1)
    tip = check_finite(tip_offset_m, "tip offset").reshape(3)
    R, t = stack(poses)
    return R @ tip + t
