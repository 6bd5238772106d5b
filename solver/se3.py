"""Rigid-body transforms: rotations, quaternions and SE(3) poses.

Conventions used throughout survive-py:

* Quaternions are **w-first**: ``(qw, qx, qy, qz)``, unit norm, Hamilton product.
  (scipy's ``Rotation`` is x,y,z,w; convert only through the helpers here.)
* A transform named ``T_a_b`` maps coordinates expressed in frame *b* into frame *a*:
  ``p_a = T_a_b @ p_b``.  Composition reads left to right: ``T_a_c = T_a_b @ T_b_c``.
* Positions are metres, angles radians.
* The tangent vector of SE(3) is ``[omega (3, rad), v (3, m)]`` (rotation first), matching GTSAM's
  ``Pose3`` and the right-perturbation ``T * Exp(xi)`` used by the solvers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

ArrayF = npt.NDArray[np.float64]

_EPS = 1e-12


def skew(v: npt.ArrayLike) -> ArrayF:
    """The 3x3 cross-product matrix ``[v]x`` with ``skew(a) @ b == cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quat_normalize(q: npt.ArrayLike) -> ArrayF:
    """Unit quaternion (w-first) with a non-negative w, so that q and -q map to one value."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise ValueError("zero-length quaternion")
    q = q / n
    sign = np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return q * sign


def quat_to_matrix(q: npt.ArrayLike) -> ArrayF:
    """Rotation matrix of a w-first quaternion (normalised first). Works on (..., 4) arrays."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: npt.ArrayLike) -> ArrayF:
    """w-first unit quaternion (w >= 0) of a 3x3 rotation matrix (Shepperd's method).  In Python
    floats (2 us, against 10 through numpy's scalars: every output row converts one)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    tr = r00 + r11 + r22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not n >= _EPS:  # (NaN too: as quat_normalize)
        return quat_normalize(q)
    w, x, y, z = (v / n for v in q)
    return np.array([-w, -x, -y, -z] if w < 0.0 else [w, x, y, z])


def quat_multiply(a: npt.ArrayLike, b: npt.ArrayLike) -> ArrayF:
    """Hamilton product ``a * b`` of w-first quaternions (rotation b first, then a)."""
    aw, ax, ay, az = np.asarray(a, dtype=float)
    bw, bx, by, bz = np.asarray(b, dtype=float)
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def so3_exp(omega: npt.ArrayLike) -> ArrayF:
    """Rotation matrix ``Exp(omega)`` of a rotation vector (radians), Rodrigues' formula."""
    w = np.asarray(omega, dtype=float)
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


def so3_log(R: npt.ArrayLike) -> ArrayF:
    """Rotation vector (radians, |.| <= pi) of a rotation matrix; stable near 0 and near pi."""
    R = np.asarray(R, dtype=float)
    q = matrix_to_quat(R)  # w >= 0 so the angle is in [0, pi]
    v = q[1:]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v  # first order: angle ~ 2|v|
    angle = 2.0 * np.arctan2(s, q[0])
    return v / s * angle


def so3_right_jacobian_inv(omega: npt.ArrayLike) -> ArrayF:
    """Inverse right Jacobian of SO(3): d Log(R Exp(d)) / d d at d = 0 for R = Exp(omega)."""
    w = np.asarray(omega, dtype=float)
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 12.0
    return np.eye(3) + 0.5 * K + (1.0 / th**2 - (1 + np.cos(th)) / (2 * th * np.sin(th))) * K @ K


def _so3_left_jacobian(omega: ArrayF) -> ArrayF:
    th = float(np.linalg.norm(omega))
    K = skew(omega)
    if th < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 6.0
    return np.eye(3) + (1 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * K @ K


@dataclass(frozen=True)
class Transform:
    """A rigid transform ``T_a_b``: rotation matrix ``R`` (3x3) and translation ``t`` (metres).

    ``T_a_b.apply(p_b)`` returns ``p_a = R @ p_b + t``.
    """

    R: ArrayF
    t: ArrayF

    @staticmethod
    def identity() -> Transform:
        return Transform(np.eye(3), np.zeros(3))

    @staticmethod
    def from_quat(q_wxyz: npt.ArrayLike, t: npt.ArrayLike = (0.0, 0.0, 0.0)) -> Transform:
        return Transform(quat_to_matrix(q_wxyz), np.asarray(t, dtype=float).copy())

    @staticmethod
    def from_xyz_qwxyz(v: npt.ArrayLike) -> Transform:
        """From ``[x, y, z, qw, qx, qy, qz]`` (libsurvive's pose order)."""
        v = np.asarray(v, dtype=float)
        return Transform.from_quat(v[3:7], v[0:3])

    @staticmethod
    def from_matrix(M: npt.ArrayLike) -> Transform:
        M = np.asarray(M, dtype=float)
        return Transform(M[:3, :3].copy(), M[:3, 3].copy())

    @staticmethod
    def exp(xi: npt.ArrayLike) -> Transform:
        """SE(3) exponential of ``[omega, v]``."""
        xi = np.asarray(xi, dtype=float)
        w, v = xi[:3], xi[3:]
        return Transform(so3_exp(w), _so3_left_jacobian(w) @ v)

    def log(self) -> ArrayF:
        """SE(3) logarithm ``[omega, v]`` with ``Transform.exp(T.log()) == T``."""
        w = so3_log(self.R)
        v = np.linalg.solve(_so3_left_jacobian(w), self.t)
        return np.concatenate([w, v])

    @property
    def quat(self) -> ArrayF:
        """Rotation as a w-first unit quaternion with w >= 0."""
        return matrix_to_quat(self.R)

    def as_xyz_qwxyz(self) -> ArrayF:
        return np.concatenate([self.t, self.quat])

    def matrix(self) -> ArrayF:
        M = np.eye(4)
        M[:3, :3] = self.R
        M[:3, 3] = self.t
        return M

    def inverse(self) -> Transform:
        Rt = self.R.T
        return Transform(Rt, -Rt @ self.t)

    def __matmul__(self, other: Transform) -> Transform:
        if not isinstance(other, Transform):
            return NotImplemented
        return Transform(self.R @ other.R, self.R @ other.t + self.t)

    def apply(self, points: npt.ArrayLike) -> ArrayF:
        """Map points (3,) or (N, 3) from frame b into frame a."""
        p = np.asarray(points, dtype=float)
        return p @ self.R.T + self.t

    def rotation_angle_to(self, other: Transform) -> float:
        """Angle (radians) of the relative rotation between two transforms."""
        return float(np.linalg.norm(so3_log(self.R.T @ other.R)))

    def distance_to(self, other: Transform) -> float:
        """Distance (metres) between the two translations."""
        return float(np.linalg.norm(self.t - other.t))


def so3_right_jacobian(omega: npt.ArrayLike) -> ArrayF:
    """Right Jacobian of SO(3): ``Exp(omega + d) ~= Exp(omega) Exp(Jr(omega) d)`` for small d."""
    w = np.asarray(omega, dtype=float)
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-6:
        return np.eye(3) - 0.5 * K + K @ K / 6.0
    return np.eye(3) - (1 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * K @ K


def skew_many(v: npt.ArrayLike) -> ArrayF:
    """Cross-product matrices of an (N, 3) array of vectors, shape (N, 3, 3)."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


# --- Vectorised helpers (arrays of rotations / poses; added for calibration, general use) -------


def matrix_to_quat_batch(R: npt.ArrayLike) -> ArrayF:
    """w-first unit quaternions (w >= 0) of rotation matrices ``(..., 3, 3)`` -> ``(..., 4)``.

    Row k of the symmetric matrix below is ``4 q_k q``; the row with the largest diagonal entry (the
    best-conditioned Shepperd branch, as in ``matrix_to_quat``) is normalised.
    """
    m = np.asarray(R, dtype=float)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    K = np.empty(m.shape[:-2] + (4, 4))
    K[..., 0, 0] = 1.0 + m00 + m11 + m22
    K[..., 1, 1] = 1.0 + m00 - m11 - m22
    K[..., 2, 2] = 1.0 - m00 + m11 - m22
    K[..., 3, 3] = 1.0 - m00 - m11 + m22
    K[..., 0, 1] = K[..., 1, 0] = m21 - m12
    K[..., 0, 2] = K[..., 2, 0] = m02 - m20
    K[..., 0, 3] = K[..., 3, 0] = m10 - m01
    K[..., 1, 2] = K[..., 2, 1] = m01 + m10
    K[..., 1, 3] = K[..., 3, 1] = m02 + m20
    K[..., 2, 3] = K[..., 3, 2] = m12 + m21
    k = np.argmax(np.diagonal(K, axis1=-2, axis2=-1), axis=-1)
    q = np.take_along_axis(K, k[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def cross_rows(a: ArrayF, b: ArrayF) -> ArrayF:
    """Cross products of (..., 3) arrays, broadcast (np.cross costs ~50 us a call)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def so3_exp_batch(omega: npt.ArrayLike) -> ArrayF:
    """Rotation matrices ``Exp(omega)`` of rotation vectors ``(..., 3)`` (radians) -> ``(..., 3, 3)``."""
    w = np.asarray(omega, dtype=float)
    th = np.linalg.norm(w, axis=-1)
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_log_batch(R: npt.ArrayLike) -> ArrayF:
    """Rotation vectors (radians, norm <= pi) of rotation matrices ``(..., 3, 3)`` -> ``(..., 3)``."""
    q = matrix_to_quat_batch(R)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    tiny = s < 1e-12
    factor = np.where(tiny, 2.0, 2.0 * np.arctan2(s, q[..., 0]) / np.where(tiny, 1.0, s))
    return v * factor[..., None]


def se3_log_batch(R: npt.ArrayLike, t: npt.ArrayLike) -> ArrayF:
    """SE(3) logarithms ``[omega, v]`` of poses given as ``R (..., 3, 3)`` and ``t (..., 3)`` -> ``(..., 6)``.

    Element-wise equal to ``Transform(R, t).log()``.
    """
    w = so3_log_batch(R)
    t = np.asarray(t, dtype=float)
    th = np.linalg.norm(w, axis=-1)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    # V^-1 = I - K/2 + c K^2 with c = (1 - (th/2) cot(th/2)) / th^2
    c = np.where(small, 1.0 / 12.0 + th**2 / 720.0, (1.0 - 0.5 * ths / np.tan(0.5 * ths)) / ths**2)
    wxt = cross_rows(w, t)
    v = t - 0.5 * wxt + c[..., None] * cross_rows(w, wxt)
    return np.concatenate([w, v], axis=-1)


def so3_right_jacobian_batch(omega: npt.ArrayLike) -> ArrayF:
    """Right Jacobians of SO(3) for rotation vectors ``(..., 3)`` -> ``(..., 3, 3)``."""
    w = np.asarray(omega, dtype=float)
    th = np.linalg.norm(w, axis=-1)
    K = skew_many(w)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    b = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (ths - np.sin(ths)) / ths**3)
    return np.eye(3) - a[..., None, None] * K + b[..., None, None] * (K @ K)


def se3_adjoint_batch(R: npt.ArrayLike, t: npt.ArrayLike) -> ArrayF:
    """Adjoints ``(..., 6, 6)`` of poses, for the ``[omega, v]`` tangent: ``T Exp(xi) T^-1 = Exp(Ad_T xi)``,
    ``Ad_T = [[R, 0], [[t]x R, R]]``."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    Ad = np.zeros(R.shape[:-2] + (6, 6))
    Ad[..., :3, :3] = R
    Ad[..., 3:, 3:] = R
    Ad[..., 3:, :3] = cross_rows(t[..., None, :], np.swapaxes(R, -1, -2)).swapaxes(-1, -2)
    return Ad
