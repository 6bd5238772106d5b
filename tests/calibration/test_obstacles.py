"""Obstacles from probed points: box (the paper's 4-point construction), plane, sphere, cylinder."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.errors import DegenerateGeometryError, InsufficientDataError
from calibration.obstacles import (
    box_from_points,
    cylinder_from_axis,
    cylinder_from_points,
    plane_from_points,
    sphere_from_points,
)
from solver.se3 import Transform, so3_exp

BOX_T = Transform(so3_exp([0.2, -0.1, 0.9]), np.array([1.2, -0.4, 0.35]))
BOX_SIZE = np.array([0.8, 0.5, 0.7])


def _corner(sx: float, sy: float, sz: float) -> np.ndarray:
    return BOX_T.apply(BOX_SIZE / 2 * np.array([sx, sy, sz]))


def test_box_from_four_points_reproduces_a_known_box() -> None:
    p1, p2 = _corner(-1, -1, -1), _corner(1, -1, -1)  # an edge along the box's x
    p3 = _corner(-1, 1, -1) + 0.3 * (p2 - p1)  # anywhere on the opposite bottom edge
    p4 = _corner(0.2, 0.4, 1)  # anywhere on the top face
    b = box_from_points(p1, p2, p3, p4, name="table")
    assert b.name == "table"
    assert np.allclose(b.size_m, BOX_SIZE, atol=1e-12)
    assert np.allclose(b.T_cell_box.t, BOX_T.t, atol=1e-12)
    assert np.allclose(b.T_cell_box.R, BOX_T.R, atol=1e-12)


def test_box_below_the_first_face_keeps_a_right_handed_frame() -> None:
    b = box_from_points([0, 0, 1], [1, 0, 1], [0, 2, 1], [0.5, 0.5, 0.2])  # top face probed, height down
    assert np.allclose(b.size_m, [1.0, 2.0, 0.8]) and np.allclose(b.T_cell_box.t, [0.5, 1.0, 0.6])
    assert np.linalg.det(b.T_cell_box.R) == pytest.approx(1.0)


def test_degenerate_boxes() -> None:
    with pytest.raises(DegenerateGeometryError):
        box_from_points([0, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 1])
    with pytest.raises(DegenerateGeometryError, match="line"):
        box_from_points([0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 0, 1])
    with pytest.raises(DegenerateGeometryError, match="height"):
        box_from_points([0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 3, 0])
    with pytest.raises(InsufficientDataError):
        sphere_from_points([[0, 0, 0], [1, 0, 0], [0, 1, 0]])


def test_plane_from_three_points() -> None:
    p = [[0.0, 0.0, 0.5], [2.0, 0.0, 0.5], [0.0, 1.0, 0.5]]
    pl = plane_from_points(p, name="floor")
    assert np.allclose(pl.T_cell_plane.R[:, 2], [0, 0, 1]) and np.allclose(pl.T_cell_plane.R[:, 0], [1, 0, 0])
    assert np.allclose(pl.T_cell_plane.t, [1.0, 0.5, 0.5]) and np.allclose(pl.size_m, [2.0, 1.0])
    flipped = plane_from_points([p[0], p[2], p[1]])
    assert np.allclose(flipped.T_cell_plane.R[:, 2], [0, 0, -1])
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        plane_from_points([[0, 0, 0], [1, 1, 1], [2, 2, 2]])


def test_sphere_fit() -> None:
    rng = np.random.default_rng(0)
    d = rng.normal(size=(12, 3))
    d[:, 2] = np.abs(d[:, 2])  # only the upper half can be probed
    pts = np.array([0.3, 0.2, 1.0]) + 0.15 * d / np.linalg.norm(d, axis=1, keepdims=True)
    s = sphere_from_points(pts + rng.normal(0, 1e-4, pts.shape))
    assert np.linalg.norm(s.center_m - [0.3, 0.2, 1.0]) < 1e-3 and abs(s.radius_m - 0.15) < 5e-4


def test_cylinder_fit_and_axis_form() -> None:
    rng = np.random.default_rng(1)
    R = so3_exp([0.4, -0.2, 0.0])
    c = np.array([1.0, 0.5, 0.6])
    th = rng.uniform(0, 2 * np.pi, 30)
    h = np.linspace(-0.25, 0.25, 30)
    pts = (np.column_stack([0.06 * np.cos(th), 0.06 * np.sin(th), h]) @ R.T) + c
    cyl = cylinder_from_points(pts + rng.normal(0, 5e-5, pts.shape))
    assert abs(cyl.radius_m - 0.06) < 3e-4 and abs(cyl.length_m - 0.5) < 2e-3
    assert abs(abs(cyl.T_cell_cylinder.R[:, 2] @ R[:, 2]) - 1.0) < 1e-5
    assert np.linalg.norm(cyl.T_cell_cylinder.t - c) < 1e-3
    ax = cylinder_from_axis([0, 0, 0], [0, 0, 2], 0.1)
    assert ax.length_m == pytest.approx(2.0) and np.allclose(ax.T_cell_cylinder.t, [0, 0, 1])
    with pytest.raises(DegenerateGeometryError):
        cylinder_from_axis([0, 0, 0], [0, 0, 1], 0.0)
