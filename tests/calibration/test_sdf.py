"""SDFormat export: the file parses, and its geometry and poses are those of the obstacles."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from calibration.obstacles import PointMarker, box_from_points, cylinder_from_axis, plane_from_points, Sphere
from calibration.sdf import matrix_to_rpy, parse_pose, rpy_to_matrix, write_sdf
from solver.se3 import Transform, so3_exp


def _floats(e: ET.Element | None) -> list[float]:
    assert e is not None and e.text is not None
    return [float(v) for v in e.text.split()]


def test_rpy_round_trip_and_convention() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = so3_exp(rng.normal(size=3))
        assert np.allclose(rpy_to_matrix(*matrix_to_rpy(R)), R, atol=1e-12)
    # SDF: R = Rz(yaw) Ry(pitch) Rx(roll)
    assert np.allclose(rpy_to_matrix(0.3, 0.0, 0.0), so3_exp([0.3, 0, 0]))
    assert np.allclose(rpy_to_matrix(0.0, 0.0, 0.5) @ rpy_to_matrix(0.0, 0.4, 0.0) @ rpy_to_matrix(0.2, 0.0, 0.0),
                       rpy_to_matrix(0.2, 0.4, 0.5))
    gimbal = so3_exp([0.0, math.pi / 2, 0.0]) @ so3_exp([0.3, 0.0, 0.0])
    assert np.allclose(rpy_to_matrix(*matrix_to_rpy(gimbal)), gimbal, atol=1e-9)


def test_world_file_geometry_and_poses(tmp_path: Path) -> None:
    T_box = Transform(so3_exp([0.1, 0.2, 0.7]), np.array([1.0, 0.5, 0.4]))
    size = np.array([0.8, 0.6, 0.5])
    c = lambda sx, sy, sz: T_box.apply(size / 2 * np.array([sx, sy, sz]))  # noqa: E731
    box = box_from_points(c(-1, -1, -1), c(1, -1, -1), c(-1, 1, -1), c(0, 0, 1), name="table")
    plane = plane_from_points([[0, 0, 0], [3, 0, 0], [0, 2, 0]], name="floor")
    cyl = cylinder_from_axis([2.0, 0.0, 0.0], [2.0, 0.0, 1.2], 0.05, name="post")
    ball = Sphere("ball", np.array([0.0, 1.0, 1.5]), 0.2)
    mark = PointMarker("p1", np.array([0.1, 0.2, 0.3]))
    path = write_sdf(tmp_path / "cell.sdf", [box, plane, cyl, ball, mark])

    root = ET.parse(path).getroot()
    assert root.tag == "sdf" and tuple(int(v) for v in root.get("version", "0").split(".")) >= (1, 6)
    world = root.find("world")
    assert world is not None
    model = world.find("model[@name='cell_obstacles']")
    assert model is not None and model.findtext("static") == "true"
    links = {link.get("name"): link for link in model.findall("link")}
    assert set(links) == {"table", "floor", "post", "ball", "p1"}

    def pose(name: str) -> Transform:
        return parse_pose(links[name].findtext("pose") or "")

    assert np.allclose(pose("table").matrix(), T_box.matrix(), atol=1e-8)
    assert np.allclose(_floats(links["table"].find("collision/geometry/box/size")), size, atol=1e-8)
    assert np.allclose(_floats(links["table"].find("visual/geometry/box/size")), size, atol=1e-8)
    assert np.allclose(_floats(links["floor"].find("collision/geometry/plane/normal")), [0, 0, 1])
    assert np.allclose(_floats(links["floor"].find("collision/geometry/plane/size")), [3, 2])
    assert np.allclose(pose("floor").t, [1.5, 1.0, 0.0])
    assert _floats(links["post"].find("collision/geometry/cylinder/radius")) == pytest.approx([0.05])
    assert _floats(links["post"].find("collision/geometry/cylinder/length")) == pytest.approx([1.2])
    assert np.allclose(pose("post").t, [2.0, 0.0, 0.6]) and np.allclose(pose("post").R[:, 2], [0, 0, 1])
    assert _floats(links["ball"].find("collision/geometry/sphere/radius")) == pytest.approx([0.2])
    assert np.allclose(pose("ball").t, [0.0, 1.0, 1.5])
    assert links["p1"].find("collision") is None and links["p1"].find("visual/geometry/sphere") is not None
    for link in links.values():  # every link can be seen
        assert link.find("visual/material/diffuse") is not None


def test_model_only_file_and_model_pose(tmp_path: Path) -> None:
    T_world_cell = Transform(so3_exp([0.0, 0.0, 0.3]), np.array([0.0, 0.0, 0.75]))
    path = write_sdf(tmp_path / "model.sdf", [Sphere("s", np.zeros(3), 0.1)], world=False,
                     model_name="cell", T_world_cell=T_world_cell)
    root = ET.parse(path).getroot()
    assert root.find("world") is None
    model = root.find("model")
    assert model is not None and model.get("name") == "cell"
    assert np.allclose(parse_pose(model.findtext("pose") or "").matrix(), T_world_cell.matrix())


def test_repeated_names_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="repeated"):
        write_sdf(tmp_path / "x.sdf", [Sphere("a", np.zeros(3), 0.1), Sphere("a", np.ones(3), 0.1)])
