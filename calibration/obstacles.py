"""Obstacles of a robot cell from probed points: points, plane, box, sphere, cylinder.

All geometry is in the cell (robot base) frame, metres. Each shape carries its pose ``T_cell_shape``
in SDFormat's convention: a box is centred on its frame, a cylinder's axis is its frame's z and it is
centred on the frame, a plane's normal is its frame's z.

The box follows the robot-cell paper's construction from 4 probed points: the x axis runs from the
first point to the second (its length is their distance); the y axis is the direction to the third
point orthogonalised against x (the width is the third point's distance from that edge line); z = x cross
y, and the height is the fourth point's signed distance along z (a negative height puts the box on the
-z side, keeping the frame right-handed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from calibration.errors import DegenerateGeometryError, InsufficientDataError
from calibration.validation import check_finite
from solver.se3 import ArrayF, Transform

#: Shorter edges / distances than this (metres) are taken as coincident points.
MIN_EXTENT_M = 1e-4


def _points(p: npt.ArrayLike, minimum: int, what: str) -> ArrayF:
    a = check_finite(p, f"{what} points").reshape(-1, 3)
    if a.shape[0] < minimum:
        raise InsufficientDataError(f"{what} needs at least {minimum} points, got {a.shape[0]}")
    return a


def _unit(v: ArrayF, what: str) -> ArrayF:
    n = float(np.linalg.norm(v))
    if n < MIN_EXTENT_M:
        raise DegenerateGeometryError(f"{what}: points (nearly) coincide ({n * 1e3:.3f} mm)")
    return v / n


@dataclass(frozen=True)
class Box:
    name: str
    T_cell_box: Transform
    size_m: ArrayF  # (length x, width y, height z)


@dataclass(frozen=True)
class Plane:
    name: str
    T_cell_plane: Transform
    size_m: ArrayF  # (x, y) extent of the finite plane drawn / collided


@dataclass(frozen=True)
class Sphere:
    name: str
    center_m: ArrayF
    radius_m: float


@dataclass(frozen=True)
class Cylinder:
    name: str
    T_cell_cylinder: Transform
    radius_m: float
    length_m: float


@dataclass(frozen=True)
class PointMarker:
    """A probed point, exported as a small visual-only sphere."""

    name: str
    position_m: ArrayF
    radius_m: float = 0.005
    collision: bool = field(default=False)


Obstacle = Box | Plane | Sphere | Cylinder | PointMarker


def box_from_points(p1: npt.ArrayLike, p2: npt.ArrayLike, p3: npt.ArrayLike, p4: npt.ArrayLike,
                    name: str = "box") -> Box:
    """Box from 4 probed points (see the module docstring)."""
    a, b, c, d = _points([p1, p2, p3, p4], 4, "box")
    length = float(np.linalg.norm(b - a))
    x = _unit(b - a, "box edge p1-p2")
    v = c - a
    w = v - (v @ x) * x
    width = float(np.linalg.norm(w))
    if width < MIN_EXTENT_M:
        raise DegenerateGeometryError("box: the third point lies on the line through the first two")
    y = w / width
    z = np.cross(x, y)
    height = float((d - a) @ z)
    if abs(height) < MIN_EXTENT_M:
        raise DegenerateGeometryError("box: the fourth point lies in the plane of the first three (zero height)")
    center = a + 0.5 * length * x + 0.5 * width * y + 0.5 * height * z
    return Box(name, Transform(np.column_stack([x, y, z]), center), np.array([length, width, abs(height)]))


def plane_from_points(points: npt.ArrayLike, name: str = "plane", size_m: npt.ArrayLike | None = None,
                      margin_m: float = 0.0) -> Plane:
    """Plane through 3 points (least squares for more). Normal: ``(p2-p1) x (p3-p1)`` for the first three
    (the right-hand rule on their order); x axis along p1->p2 in the plane. The frame sits at the centre
    of the points' bounding rectangle in the plane, whose size (plus ``margin_m`` each side) is the
    plane's size unless ``size_m`` (x, y) is given."""
    p = _points(points, 3, "plane")
    n0 = np.cross(p[1] - p[0], p[2] - p[0])
    if np.linalg.norm(n0) < MIN_EXTENT_M**2:
        raise DegenerateGeometryError("plane: the first three points are (nearly) collinear")
    centroid = p.mean(axis=0)
    _, _, Vt = np.linalg.svd(p - centroid)
    z = Vt[2] if p.shape[0] > 3 else n0 / np.linalg.norm(n0)
    if z @ n0 < 0:
        z = -z
    x = _unit((p[1] - p[0]) - ((p[1] - p[0]) @ z) * z, "plane edge p1-p2")
    y = np.cross(z, x)
    uv = (p - centroid) @ np.column_stack([x, y])
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    origin = centroid + x * (lo[0] + hi[0]) / 2 + y * (lo[1] + hi[1]) / 2
    size = np.asarray(size_m, dtype=float).reshape(2) if size_m is not None else (hi - lo) + 2 * margin_m
    return Plane(name, Transform(np.column_stack([x, y, z]), origin), size)


def sphere_from_points(points: npt.ArrayLike, name: str = "sphere") -> Sphere:
    """Least-squares sphere through at least 4 surface points (algebraic fit refined geometrically)."""
    p = _points(points, 4, "sphere")
    M = np.column_stack([2 * p, np.ones(len(p))])
    if np.linalg.matrix_rank(M, tol=MIN_EXTENT_M) < 4:
        raise DegenerateGeometryError("sphere: the points are (nearly) coplanar")
    sol, *_ = np.linalg.lstsq(M, np.sum(p**2, axis=1), rcond=None)
    c0 = sol[:3]
    r0 = math.sqrt(max(sol[3] + c0 @ c0, 0.0))
    fit = least_squares(lambda s: np.linalg.norm(p - s[:3], axis=1) - s[3], np.append(c0, r0), method="lm")
    return Sphere(name, fit.x[:3], float(abs(fit.x[3])))


def cylinder_from_axis(p_base: npt.ArrayLike, p_top: npt.ArrayLike, radius_m: float,
                       name: str = "cylinder") -> Cylinder:
    """Cylinder from the centres of its two end faces and its radius."""
    a, b = _points([p_base, p_top], 2, "cylinder")
    z = _unit(b - a, "cylinder axis")
    if not radius_m > 0:
        raise DegenerateGeometryError(f"cylinder radius must be positive, got {radius_m}")
    return Cylinder(name, Transform(_frame_with_z(z), (a + b) / 2), float(radius_m), float(np.linalg.norm(b - a)))


def _frame_with_z(z: ArrayF) -> ArrayF:
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _cylinder_fit(p: ArrayF, axis0: ArrayF) -> tuple[float, ArrayF]:
    """Fit with the axis started at ``axis0``; returns (rms, [centre(3), axis(3), radius])."""
    R0 = _frame_with_z(axis0)
    c = p.mean(axis=0)
    uv = (p - c) @ R0[:, :2]
    A = np.column_stack([2 * uv, np.ones(len(uv))])
    sol, *_ = np.linalg.lstsq(A, np.sum(uv**2, axis=1), rcond=None)
    c_uv = sol[:2]
    r0 = math.sqrt(max(sol[2] + c_uv @ c_uv, 1e-12))

    def res(s: ArrayF) -> ArrayF:  # s = [a, b (axis tilt about R0's x, y), cu, cv (centre), r]
        axis = R0 @ _unit(np.array([s[1], -s[0], 1.0]), "cylinder axis")
        centre = c + R0[:, :2] @ s[2:4]
        d = p - centre
        radial = d - np.outer(d @ axis, axis)
        return np.linalg.norm(radial, axis=1) - s[4]

    fit = least_squares(res, np.array([0.0, 0.0, c_uv[0], c_uv[1], r0]), method="lm")
    s = fit.x
    axis = R0 @ _unit(np.array([s[1], -s[0], 1.0]), "cylinder axis")
    return float(np.sqrt(np.mean(fit.fun**2))), np.concatenate([c + R0[:, :2] @ s[2:4], axis, [abs(s[4])]])


def cylinder_from_points(points: npt.ArrayLike, name: str = "cylinder",
                         axis_hint: npt.ArrayLike | None = None) -> Cylinder:
    """Least-squares cylinder through at least 6 surface points spread around it and along it.

    The axis is started from ``axis_hint`` if given, else from each principal direction of the points
    in turn (keeping the best fit). The length spans the points' extent along the axis.
    """
    p = _points(points, 6, "cylinder")
    starts = ([_unit(check_finite(axis_hint, "axis hint").reshape(3), "axis hint")] if axis_hint is not None
              else list(np.linalg.svd(p - p.mean(axis=0))[2]))
    best = min((_cylinder_fit(p, a) for a in starts), key=lambda f: f[0])
    centre, axis, radius = best[1][:3], best[1][3:6], float(best[1][6])
    s = (p - centre) @ axis
    length = float(s.max() - s.min())
    if length < MIN_EXTENT_M or radius < MIN_EXTENT_M:
        raise DegenerateGeometryError("cylinder: the points span no length or radius along the fitted axis")
    mid = centre + axis * (s.max() + s.min()) / 2
    return Cylinder(name, Transform(_frame_with_z(axis), mid), radius, length)
