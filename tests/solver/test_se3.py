"""solver.se3: the quaternion of a rotation matrix on each of Shepperd's four branches."""

import numpy as np
import pytest

from solver.se3 import matrix_to_quat, quat_to_matrix, so3_exp


@pytest.mark.parametrize("axis", [None, 0, 1, 2])
def test_matrix_to_quat_inverts_quat_to_matrix_with_w_non_negative(axis):
    """Rotations near the identity (trace > 0) and near half-turns about x, y, z (the other
    branches): the matrix back, the same value as the numpy formula, and w >= 0."""
    rng = np.random.default_rng(5 if axis is None else axis)
    for _ in range(200):
        if axis is None:
            R = so3_exp(rng.normal(0, 0.5, 3))
        else:
            w = np.zeros(3)
            w[axis] = np.pi
            R = so3_exp(w + rng.normal(0, 0.2, 3))
        q = matrix_to_quat(R)
        assert q.shape == (4,) and q[0] >= 0.0
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        assert np.allclose(quat_to_matrix(q), R, atol=1e-14)
        # against the textbook formula on the same branch (w from the trace where it is large)
        if np.trace(R) > 0:
            w0 = 0.5 * np.sqrt(1.0 + np.trace(R))
            ref = np.array([w0, (R[2, 1] - R[1, 2]) / (4 * w0), (R[0, 2] - R[2, 0]) / (4 * w0),
                            (R[1, 0] - R[0, 1]) / (4 * w0)])
            assert np.allclose(q, ref, atol=1e-15)

