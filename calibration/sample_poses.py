"""Sample poses for a hand-eye run: positions in a spherical volume element about the robot base,
orientations from the sphere's normal at a second, independently drawn point.

Spherical coordinates in the robot base frame (metres, radians): ``r`` the distance from the base
origin, ``theta`` the azimuth about the base z axis (from +x towards +y), ``phi`` the polar angle from
+z. A point is ``r (cos theta sin phi, sin theta sin phi, cos phi)``; the sphere's outward normal there
is the z axis of ``Rz(theta) Ry(phi)``.

Each pose takes its position from a point drawn in the (narrow) position ranges and its orientation
``Rz(theta2) Ry(phi2) Rz(roll)`` from a second point drawn in wider ranges plus a roll about that
normal, so the translations between stops stay small (a compact, well-tracked volume) while the
rotations between them are large (what hand-eye calibration needs). The tool z axis then points along
the outward normal (``inward=True`` flips it towards the base).

Defaults follow the robot-cell paper (vive_rrcc's launch files): r in [1.4, 1.6] m,
theta in [-1.25, -0.75] pi/4, phi in [0.5, 0.75] pi/4 for the position; for the orientation theta2
within pi/4 of the position's centre azimuth ([-2, 0] pi/4), phi2 in [1.25, 2.75] pi/4, and the fixed
roll of -pi/4 the paper applies (``roll_range_rad`` may widen it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calibration.errors import InsufficientDataError, InvalidPoseError
from solver.se3 import ArrayF, Transform

Range = tuple[float, float]

_Q = math.pi / 4


def _rz(a: float) -> ArrayF:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a: float) -> ArrayF:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def sphere_frame(theta_rad: float, phi_rad: float) -> ArrayF:
    """``Rz(theta) Ry(phi)``: its z axis is the outward sphere normal at azimuth theta, polar angle phi."""
    return _rz(theta_rad) @ _ry(phi_rad)


def sphere_point(r_m: float, theta_rad: float, phi_rad: float) -> ArrayF:
    """Cartesian point (metres) of spherical coordinates about the base origin."""
    return r_m * sphere_frame(theta_rad, phi_rad)[:, 2]


@dataclass(frozen=True)
class SphereSampling:
    """Ranges (min, max) of the sample-pose generator; see the module docstring for the geometry."""

    r_range_m: Range = (1.4, 1.6)
    theta_range_rad: Range = (-1.25 * _Q, -0.75 * _Q)
    phi_range_rad: Range = (0.5 * _Q, 0.75 * _Q)
    orientation_theta_range_rad: Range = (-2.0 * _Q, 0.0)
    orientation_phi_range_rad: Range = (1.25 * _Q, 2.75 * _Q)
    roll_range_rad: Range = (-_Q, -_Q)
    inward: bool = False
    center_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("r_range_m", "theta_range_rad", "phi_range_rad", "orientation_theta_range_rad",
                     "orientation_phi_range_rad", "roll_range_rad"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise InvalidPoseError(f"{name}: need finite min <= max, got ({lo}, {hi})")
        if self.r_range_m[0] <= 0.0:
            raise InvalidPoseError(f"r_range_m must be positive, got {self.r_range_m}")


def generate_sample_poses(n: int, seed: int = 0, sampling: SphereSampling | None = None) -> list[Transform]:
    """``n`` tool poses ``T_base_tool`` drawn uniformly in the ranges; the same ``seed`` gives the same list."""
    if n < 1:
        raise InsufficientDataError(f"need at least one sample pose, got n={n}")
    s = sampling or SphereSampling()
    rng = np.random.default_rng(seed)
    flip = np.diag([1.0, -1.0, -1.0])  # rotate pi about x: tool z points inwards
    center = np.asarray(s.center_m, dtype=float)
    poses = []
    for _ in range(n):
        r, th, ph = (rng.uniform(*s.r_range_m), rng.uniform(*s.theta_range_rad), rng.uniform(*s.phi_range_rad))
        th2, ph2 = rng.uniform(*s.orientation_theta_range_rad), rng.uniform(*s.orientation_phi_range_rad)
        roll = rng.uniform(*s.roll_range_rad)
        R = sphere_frame(th2, ph2) @ _rz(roll)
        if s.inward:
            R = R @ flip
        poses.append(Transform(R, center + sphere_point(r, th, ph)))
    return poses
