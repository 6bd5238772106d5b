"""Pose averaging: weighted rotation mean (largest eigenvector, sign-invariant), position mean, and a
robust variant that drops outlying samples.

Typical use: the ~120 samples of a stationary tracker at one robot stop, or the per-stop estimates of the
cell transform ``T_base_world``. Quaternions are w-first; positions metres; angles radians.

The rotation mean is the one of Markley et al. (2007): the unit quaternion ``q`` maximising
``sum_i w_i (q . q_i)^2``, i.e. the eigenvector of the largest eigenvalue of ``sum_i w_i q_i q_i^T``.
It does not depend on the sign of any ``q_i`` and equals the chordal L2 mean of the rotation matrices.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calibration.errors import InsufficientDataError, InvalidPoseError
from calibration.pose_arrays import stack
from calibration.validation import check_finite, check_transforms, check_unit_quaternions
from solver.se3 import ArrayF, Transform, matrix_to_quat_batch, quat_normalize, quat_to_matrix, so3_log_batch

_MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution times this is its standard deviation


def _weights(weights: npt.ArrayLike | None, n: int) -> ArrayF:
    if n == 0:
        raise InsufficientDataError("cannot average zero samples")
    if weights is None:
        return np.full(n, 1.0 / n)
    w = check_finite(weights, "weights").reshape(-1)
    if w.shape[0] != n:
        raise InvalidPoseError(f"got {w.shape[0]} weights for {n} samples")
    if np.any(w < 0.0) or w.sum() <= 0.0:
        raise InvalidPoseError("weights must be non-negative with a positive sum")
    return w / w.sum()


def average_quaternions(q_wxyz: npt.ArrayLike, weights: npt.ArrayLike | None = None) -> ArrayF:
    """Weighted mean rotation of unit w-first quaternions ``(N, 4)``; returns ``(4,)`` with w >= 0.

    Sign-invariant: replacing any ``q_i`` by ``-q_i`` gives the same result.
    """
    q = check_unit_quaternions(q_wxyz, "quaternion")
    w = _weights(weights, q.shape[0])
    M = np.einsum("i,ij,ik->jk", w, q, q)
    _, vecs = np.linalg.eigh(M)  # ascending eigenvalues
    return quat_normalize(vecs[:, -1])


def average_positions(p_m: npt.ArrayLike, weights: npt.ArrayLike | None = None) -> ArrayF:
    """Weighted mean of positions ``(N, 3)`` in metres."""
    p = check_finite(p_m, "positions").reshape(-1, 3)
    return _weights(weights, p.shape[0]) @ p


def average_poses(transforms: Sequence[Transform], weights: npt.ArrayLike | None = None) -> Transform:
    """Weighted mean pose: eigenvector rotation mean and arithmetic position mean."""
    ts = check_transforms(transforms, "pose", minimum=1)
    R, t = stack(ts)
    q = matrix_to_quat_batch(R)
    return Transform(quat_to_matrix(average_quaternions(q, weights)), average_positions(t, weights))


@dataclass(frozen=True)
class RobustAverage:
    """Result of ``robust_average_poses``.

    ``pose`` averages the samples flagged in ``inliers``; ``rotation_deviation_rad`` and
    ``position_deviation_m`` are every sample's distance from ``pose``.
    """

    pose: Transform
    inliers: npt.NDArray[np.bool_]
    rotation_deviation_rad: ArrayF
    position_deviation_m: ArrayF

    @property
    def n_dropped(self) -> int:
        return int(np.count_nonzero(~self.inliers))


def _threshold(d: ArrayF, k: float, floor: float) -> float:
    med = float(np.median(d))
    mad = float(np.median(np.abs(d - med)))
    return max(med + k * _MAD_TO_SIGMA * mad, floor)


def robust_average_poses(
    transforms: Sequence[Transform],
    weights: npt.ArrayLike | None = None,
    k: float = 4.0,
    max_iterations: int = 10,
    min_rotation_threshold_rad: float = 1e-6,
    min_position_threshold_m: float = 1e-6,
) -> RobustAverage:
    """Mean pose after dropping outliers.

    Iterates: average the current inliers, measure each sample's rotation angle and position distance
    from that mean, and keep the samples whose both distances are below ``median + k * 1.4826 * MAD``
    (of the inliers' distances; never below the ``min_*_threshold`` floors, so noise-free data keeps
    every sample). Stops when the inlier set no longer changes.
    """
    ts = check_transforms(transforms, "pose", minimum=1)
    R, t = stack(ts)
    w_all = _weights(weights, len(ts))
    q = matrix_to_quat_batch(R)
    inliers = np.ones(len(ts), dtype=bool)
    for _ in range(max_iterations):
        q_mean = average_quaternions(q[inliers], w_all[inliers])
        p_mean = average_positions(t[inliers], w_all[inliers])
        R_mean = quat_to_matrix(q_mean)
        d_rot = np.linalg.norm(so3_log_batch(np.swapaxes(R, 1, 2) @ R_mean), axis=1)
        d_pos = np.linalg.norm(t - p_mean, axis=1)
        thr_rot = _threshold(d_rot[inliers], k, min_rotation_threshold_rad)
        thr_pos = _threshold(d_pos[inliers], k, min_position_threshold_m)
        new = (d_rot <= thr_rot) & (d_pos <= thr_pos)
        if not new.any():  # cannot happen with a median threshold, but never average nothing
            break
        if np.array_equal(new, inliers):
            break
        inliers = new
    pose = Transform(quat_to_matrix(average_quaternions(q[inliers], w_all[inliers])),
                     average_positions(t[inliers], w_all[inliers]))
    d_rot = np.linalg.norm(so3_log_batch(np.swapaxes(R, 1, 2) @ pose.R), axis=1)
    d_pos = np.linalg.norm(t - pose.t, axis=1)
    return RobustAverage(pose, inliers, d_rot, d_pos)
