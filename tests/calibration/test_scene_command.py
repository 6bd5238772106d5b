"""``survive-py scene SCENE.json -o cell.sdf``: obstacles from points and from probe poses."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from calibration.pose_io import pose_to_dict, write_pose_list
from calibration.sdf import parse_pose
from solver.se3 import Transform, so3_exp
from survive_py.commands.scene import scene

Y = Transform(so3_exp([0.0, 0.0, 0.8]), np.array([1.5, -0.5, 0.1]))  # T_base_world
TIP = np.array([0.0, 0.0, 0.1])


def _probe_at(p_world: np.ndarray, k: int) -> Transform:
    R = so3_exp([0.3 * k, -0.2, 0.1 * k])
    return Transform(R, p_world - R @ TIP)


def test_scene_to_sdf(tmp_path: Path) -> None:
    corners_cell = np.array([[0.5, 0.5, 0.0], [1.5, 0.5, 0.0], [0.7, 1.1, 0.0], [1.0, 0.8, 0.75]])
    corners_world = Y.inverse().apply(corners_cell)
    write_pose_list(tmp_path / "table.csv", [_probe_at(p, k) for k, p in enumerate(corners_world)])
    (tmp_path / "cal.json").write_text(json.dumps({"X": pose_to_dict(Transform.identity()), "Y": pose_to_dict(Y)}))
    (tmp_path / "probe.json").write_text(json.dumps({"tip_offset_m": list(TIP)}))
    spec = {
        "name": "robot_cell",
        "obstacles": [
            {"type": "box", "name": "table", "probe_poses": "table.csv"},
            {"type": "plane", "name": "floor", "points": [[0, 0, 0], [2, 0, 0], [0, 2, 0]], "size": [6, 6]},
            {"type": "sphere", "name": "ball", "center": [0, 1, 1], "radius": 0.1},
            {"type": "cylinder", "name": "post", "base": [2, 2, 0], "top": [2, 2, 1.5], "radius": 0.04},
            {"type": "point", "name": "mark", "points": [[0.1, 0.2, 0.3]], "frame": "tracking"},
        ],
    }
    (tmp_path / "scene.json").write_text(json.dumps(spec))
    r = CliRunner().invoke(scene, [str(tmp_path / "scene.json"), "-o", str(tmp_path / "cell.sdf"),
                                  "-c", str(tmp_path / "cal.json"), "--probe", str(tmp_path / "probe.json")])
    assert r.exit_code == 0, r.output
    root = ET.parse(tmp_path / "cell.sdf").getroot()
    model = root.find("world/model[@name='robot_cell']")
    assert model is not None
    links = {link.get("name"): link for link in model.findall("link")}
    assert set(links) == {"table", "floor", "ball", "post", "mark"}
    table = parse_pose(links["table"].findtext("pose") or "")
    size = [float(v) for v in (links["table"].findtext("collision/geometry/box/size") or "").split()]
    assert np.allclose(size, [1.0, 0.6, 0.75], atol=1e-6)
    assert np.allclose(table.t, [1.0, 0.8, 0.375], atol=1e-6) and np.allclose(table.R, np.eye(3), atol=1e-6)
    mark = parse_pose(links["mark"].findtext("pose") or "")
    assert np.allclose(mark.t, Y.apply([0.1, 0.2, 0.3]), atol=1e-8)


def test_scene_errors(tmp_path: Path) -> None:
    (tmp_path / "s.json").write_text(json.dumps({"obstacles": [{"type": "box", "points": [[0, 0, 0]] * 3}]}))
    r = CliRunner().invoke(scene, [str(tmp_path / "s.json"), "-o", str(tmp_path / "o.sdf")])
    assert r.exit_code == 1 and "exactly 4 points" in r.output
    (tmp_path / "s.json").write_text(json.dumps({"obstacles": [{"type": "point", "points": [[0, 0, 0]],
                                                                "frame": "tracking"}]}))
    r = CliRunner().invoke(scene, [str(tmp_path / "s.json"), "-o", str(tmp_path / "o.sdf")])
    assert r.exit_code == 1 and "calibration" in r.output
    (tmp_path / "s.json").write_text(json.dumps({"obstacles": [{"type": "torus", "points": []}]}))
    r = CliRunner().invoke(scene, [str(tmp_path / "s.json"), "-o", str(tmp_path / "o.sdf")])
    assert r.exit_code == 1 and "type must be one of" in r.output
