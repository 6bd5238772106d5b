"""Scene descriptions (JSON) -> obstacles in the cell frame.

A scene file::

    {
      "name": "cell_obstacles",                  # SDF model name (optional)
      "frame": "cell",                           # default frame of "points": "cell" or "tracking"
      "obstacles": [
        {"type": "box", "name": "table", "points": [[x, y, z], [..], [..], [..]]},
        {"type": "plane", "name": "floor", "points": [[..], [..], [..]], "size": [4.0, 4.0]},
        {"type": "sphere", "name": "ball", "points": [[..], ...]},          # >= 4 surface points
        {"type": "sphere", "name": "ball2", "center": [x, y, z], "radius": 0.1},
        {"type": "cylinder", "name": "post", "points": [[..], ...]},        # >= 6 surface points
        {"type": "cylinder", "name": "post2", "base": [..], "top": [..], "radius": 0.05},
        {"type": "point", "name": "p1", "points": [[x, y, z]]},
        {"type": "box", "name": "bin", "probe_poses": "bin.csv"}            # probe poses, 1 per point
      ]
    }

Points are metres. ``"points"`` are in the obstacle's ``"frame"`` (or the file's); ``"probe_poses"`` names
a pose-list file (relative to the scene file) of probe poses ``T_world_probe`` in the tracking frame,
turned into tip points with the probe's tip offset. Points in the tracking frame are mapped into the
cell by ``T_base_world``; centres, axis points and radii of explicit shapes are in the cell frame.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calibration.errors import CalibrationError, PoseFileError
from calibration.obstacles import (
    Obstacle,
    PointMarker,
    Sphere,
    box_from_points,
    cylinder_from_axis,
    cylinder_from_points,
    plane_from_points,
    sphere_from_points,
)
from calibration.pose_io import read_pose_list
from calibration.probe import tip_points
from calibration.validation import check_finite
from solver.se3 import ArrayF, Transform

SHAPES = ("box", "plane", "sphere", "cylinder", "point")


@dataclass(frozen=True)
class Scene:
    name: str
    obstacles: list[Obstacle]


def _vec(v: Any, where: str) -> ArrayF:
    try:
        return check_finite(v, where).reshape(3)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, CalibrationError):
            raise
        raise PoseFileError(f"{where}: expected [x, y, z] in metres") from None


def _points(ob: Mapping[str, Any], where: str, base_dir: Path, default_frame: str,
            T_base_world: Transform | None, tip_offset_m: ArrayF | None) -> ArrayF:
    if "probe_poses" in ob:
        if tip_offset_m is None:
            raise CalibrationError(f"{where}: \"probe_poses\" needs the probe's tip offset (calibrate pivot)")
        pts = tip_points(read_pose_list(base_dir / str(ob["probe_poses"])), tip_offset_m)
        frame = "tracking"
    elif "points" in ob:
        try:
            pts = check_finite(ob["points"], f"{where} points").reshape(-1, 3)
        except ValueError as exc:
            if isinstance(exc, CalibrationError):
                raise
            raise PoseFileError(f"{where}: \"points\" must be a list of [x, y, z]") from None
        frame = str(ob.get("frame", default_frame))
    else:
        raise PoseFileError(f"{where}: give \"points\" or \"probe_poses\"")
    if frame not in ("cell", "tracking"):
        raise PoseFileError(f"{where}: frame must be \"cell\" or \"tracking\", got {frame!r}")
    if frame == "tracking":
        if T_base_world is None:
            raise CalibrationError(f"{where}: points in the tracking frame need the cell calibration (Y)")
        pts = T_base_world.apply(pts)
    return pts


def _obstacle(ob: Mapping[str, Any], i: int, base_dir: Path, default_frame: str,
              T_base_world: Transform | None, tip: ArrayF | None) -> Obstacle:
    kind = ob.get("type")
    name = str(ob.get("name", f"{kind}_{i}"))
    where = f"obstacle {i} ({name})"
    if kind not in SHAPES:
        raise PoseFileError(f"{where}: type must be one of {', '.join(SHAPES)}, got {kind!r}")

    def pts() -> ArrayF:
        return _points(ob, where, base_dir, default_frame, T_base_world, tip)

    if kind == "box":
        p = pts()
        if len(p) != 4:
            raise PoseFileError(f"{where}: a box takes exactly 4 points, got {len(p)}")
        return box_from_points(p[0], p[1], p[2], p[3], name=name)
    if kind == "plane":
        return plane_from_points(pts(), name=name, size_m=ob.get("size"))
    if kind == "sphere":
        if "center" in ob:
            return Sphere(name, _vec(ob["center"], where + " center"), _radius(ob, where))
        return sphere_from_points(pts(), name=name)
    if kind == "cylinder":
        if "base" in ob:
            return cylinder_from_axis(_vec(ob["base"], where + " base"), _vec(ob["top"], where + " top"),
                                      _radius(ob, where), name=name)
        return cylinder_from_points(pts(), name=name)
    p = pts()
    if len(p) != 1:
        raise PoseFileError(f"{where}: a point takes exactly 1 point, got {len(p)}")
    return PointMarker(name, p[0], _radius(ob, where, 0.005))


def _radius(ob: Mapping[str, Any], where: str, default: float | None = None) -> float:
    """``ob["radius"]`` (metres) as a positive finite number, else a ``PoseFileError`` saying where."""
    if "radius" not in ob and default is not None:
        return default
    if "radius" not in ob:
        raise PoseFileError(f"{where}: needs a radius (metres)")
    v = ob["radius"]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise PoseFileError(f"{where}: radius must be a positive number of metres, got {v!r}")
    return float(v)


def load_scene(path: str | Path, T_base_world: Transform | None = None,
               tip_offset_m: ArrayF | None = None) -> Scene:
    """Obstacles (cell frame) of a scene file; see the module docstring for the format."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise PoseFileError(f"{p}: cannot open ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise PoseFileError(f"{p}: not valid JSON ({exc})") from None
    if not isinstance(doc, Mapping) or not isinstance(doc.get("obstacles"), list) or not doc["obstacles"]:
        raise PoseFileError(f"{p}: expected {{\"obstacles\": [...]}} with at least one obstacle")
    frame = str(doc.get("frame", "cell"))
    obs = []
    for i, ob in enumerate(doc["obstacles"]):
        if not isinstance(ob, Mapping):
            raise PoseFileError(f"{p}: obstacle {i} is not an object")
        obs.append(_obstacle(ob, i, p.parent, frame, T_base_world, tip_offset_m))
    names = [o.name for o in obs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PoseFileError(f"{p}: obstacle names must be unique; repeated: {', '.join(dup)}")
    return Scene(str(doc.get("name", "cell_obstacles")), obs)


def read_tip_offset(path: str | Path) -> ArrayF:
    """``tip_offset_m`` from a ``calibrate pivot --json`` file."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        return _vec(doc["tip_offset_m"], f"{path} tip_offset_m")
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        raise PoseFileError(f"{path}: expected a JSON object with \"tip_offset_m\" (calibrate pivot --json)") from None


__all__ = ["SHAPES", "Scene", "load_scene", "read_tip_offset"]
