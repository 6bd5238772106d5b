"""Checks on pose inputs, raising the typed errors of ``calibration.errors``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from calibration.errors import InsufficientDataError, InvalidPoseError
from solver.se3 import Transform

#: Largest accepted deviation of a quaternion's norm from 1 (inputs are normalised after the check).
UNIT_QUATERNION_TOLERANCE = 1e-3
#: Largest accepted entry of ``R^T R - I`` for a rotation matrix.
ORTHONORMAL_TOLERANCE = 1e-6


def check_finite(values: npt.ArrayLike, what: str) -> np.ndarray:
    """``values`` as a float array; ``InvalidPoseError`` naming ``what`` if any entry is NaN or inf."""
    a = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise InvalidPoseError(f"{what} contains NaN or inf (first at index {tuple(int(i) for i in bad)})")
    return a


def check_unit_quaternions(q_wxyz: npt.ArrayLike, what: str = "quaternion") -> np.ndarray:
    """Unit-norm w-first quaternions ``(N, 4)`` (normalised); error if any norm is off by more than 1e-3."""
    q = check_finite(q_wxyz, what)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != 4:
        raise InvalidPoseError(f"{what}: expected quaternions of shape (N, 4) (w, x, y, z), got {q.shape}")
    n = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(n - 1.0) > UNIT_QUATERNION_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise InvalidPoseError(
            f"{what} {i}: norm {n[i]:.6g} is not 1 (w-first unit quaternion expected, tolerance "
            f"{UNIT_QUATERNION_TOLERANCE})"
        )
    return q / n[:, None]


def check_transforms(transforms: Sequence[Transform], what: str, minimum: int = 1) -> list[Transform]:
    """A list of at least ``minimum`` finite rigid transforms with rotations in SO(3)."""
    ts = list(transforms)
    if len(ts) < minimum:
        raise InsufficientDataError(f"{what}: need at least {minimum} poses, got {len(ts)}")
    if not ts:
        return ts
    for i, T in enumerate(ts):
        if not isinstance(T, Transform):
            raise InvalidPoseError(f"{what} {i}: expected a solver.se3.Transform, got {type(T).__name__}")
        if np.shape(T.R) != (3, 3) or np.shape(T.t) != (3,):
            raise InvalidPoseError(f"{what} {i}: rotation must be 3x3 and translation a 3-vector")
    R = np.array([T.R for T in ts], dtype=float)
    t = np.array([T.t for T in ts], dtype=float)
    bad = np.flatnonzero(~(np.isfinite(R).all(axis=(1, 2)) & np.isfinite(t).all(axis=1)))
    if bad.size:
        raise InvalidPoseError(f"{what} {int(bad[0])}: NaN or inf in the pose")
    err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.einsum("ni,ni->n", R[:, 0], np.cross(R[:, 1], R[:, 2]))
    bad = np.flatnonzero((err > ORTHONORMAL_TOLERANCE) | (det <= 0.0))
    if bad.size:
        raise InvalidPoseError(f"{what} {int(bad[0])}: rotation matrix is not a proper rotation (SO(3))")
    return ts


def check_same_length(a: Sequence[object], b: Sequence[object], what_a: str, what_b: str) -> None:
    if len(a) != len(b):
        raise InsufficientDataError(f"{what_a} ({len(a)}) and {what_b} ({len(b)}) must have one entry per stop")
