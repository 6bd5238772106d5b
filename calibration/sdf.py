"""SDFormat export of cell obstacles: a static model (one link per obstacle, with collision and visual
geometry) or a world holding that model, which Gazebo loads.

Poses are SDFormat's ``x y z roll pitch yaw`` (metres, radians), the rotation being
``Rz(yaw) Ry(pitch) Rx(roll)``; each link's pose is relative to the model, the model's to the world.
Written with ``xml.etree``; SDFormat version 1.7 (Gazebo 11 and gz-sim load it).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from calibration.obstacles import Box, Cylinder, Obstacle, Plane, PointMarker, Sphere
from solver.se3 import ArrayF, Transform

SDF_VERSION = "1.7"

_COLOURS: dict[type, tuple[float, float, float, float]] = {
    Box: (0.8, 0.45, 0.1, 1.0), Plane: (0.6, 0.6, 0.6, 1.0), Sphere: (0.2, 0.5, 0.8, 1.0),
    Cylinder: (0.3, 0.7, 0.3, 1.0), PointMarker: (0.9, 0.1, 0.1, 1.0),
}


def matrix_to_rpy(R: ArrayF) -> ArrayF:
    """``(roll, pitch, yaw)`` (radians) with ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    R = np.asarray(R, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put all of the remaining rotation in yaw
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> ArrayF:
    """``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def pose_text(T: Transform) -> str:
    """SDFormat ``<pose>`` text of a transform."""
    vals = list(T.t) + list(matrix_to_rpy(T.R))
    return " ".join(f"{v:.9g}" if abs(v) > 1e-12 else "0" for v in vals)


def parse_pose(text: str) -> Transform:
    """Transform of an SDFormat ``<pose>`` text (``x y z roll pitch yaw``)."""
    v = [float(s) for s in text.split()]
    if len(v) != 6:
        raise ValueError(f"an SDF pose has 6 numbers, got {text!r}")
    return Transform(rpy_to_matrix(*v[3:]), np.array(v[:3]))


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrs: str) -> ET.Element:
    e = ET.SubElement(parent, tag, attrs)
    if text is not None:
        e.text = text
    return e


def _nums(v: Iterable[float]) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def _geometry(parent: ET.Element, ob: Obstacle) -> None:
    g = _sub(parent, "geometry")
    if isinstance(ob, Box):
        _sub(_sub(g, "box"), "size", _nums(ob.size_m))
    elif isinstance(ob, Plane):
        p = _sub(g, "plane")
        _sub(p, "normal", "0 0 1")
        _sub(p, "size", _nums(ob.size_m))
    elif isinstance(ob, Sphere | PointMarker):
        _sub(_sub(g, "sphere"), "radius", f"{ob.radius_m:.9g}")
    elif isinstance(ob, Cylinder):
        c = _sub(g, "cylinder")
        _sub(c, "radius", f"{ob.radius_m:.9g}")
        _sub(c, "length", f"{ob.length_m:.9g}")
    else:  # pragma: no cover - the Obstacle union is closed
        raise TypeError(f"not an obstacle: {type(ob).__name__}")


def obstacle_pose(ob: Obstacle) -> Transform:
    """``T_cell_obstacle`` of any obstacle (spheres and points: identity rotation)."""
    if isinstance(ob, Box):
        return ob.T_cell_box
    if isinstance(ob, Plane):
        return ob.T_cell_plane
    if isinstance(ob, Cylinder):
        return ob.T_cell_cylinder
    if isinstance(ob, Sphere):
        return Transform(np.eye(3), np.asarray(ob.center_m, dtype=float))
    return Transform(np.eye(3), np.asarray(ob.position_m, dtype=float))


def model_element(obstacles: Sequence[Obstacle], name: str = "cell_obstacles",
                  T_world_cell: Transform | None = None) -> ET.Element:
    """A static ``<model>`` with one link per obstacle."""
    names = [ob.name for ob in obstacles]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"obstacle names must be unique in an SDF model; repeated: {', '.join(dup)}")
    model = ET.Element("model", {"name": name})
    _sub(model, "static", "true")
    _sub(model, "pose", pose_text(T_world_cell or Transform.identity()))
    for ob in obstacles:
        link = _sub(model, "link", name=ob.name)
        _sub(link, "pose", pose_text(obstacle_pose(ob)))
        if not isinstance(ob, PointMarker) or ob.collision:
            _geometry(_sub(link, "collision", name=f"{ob.name}_collision"), ob)
        visual = _sub(link, "visual", name=f"{ob.name}_visual")
        _geometry(visual, ob)
        colour = _nums(_COLOURS[type(ob)])
        mat = _sub(visual, "material")
        _sub(mat, "ambient", colour)
        _sub(mat, "diffuse", colour)
    return model


def sdf_document(obstacles: Sequence[Obstacle], model_name: str = "cell_obstacles", world: bool = True,
                 world_name: str = "cell", T_world_cell: Transform | None = None,
                 ground_plane: bool = False) -> ET.ElementTree:
    """``<sdf>`` document: a world (with a sun light, optionally a ground plane) holding the obstacle
    model, or (``world=False``) the model alone, as a Gazebo model's ``model.sdf``."""
    root = ET.Element("sdf", {"version": SDF_VERSION})
    model = model_element(obstacles, model_name, T_world_cell)
    if not world:
        root.append(model)
        return ET.ElementTree(root)
    w = _sub(root, "world", name=world_name)
    light = _sub(w, "light", name="sun", type="directional")
    _sub(light, "cast_shadows", "true")
    _sub(light, "pose", "0 0 10 0 0 0")
    _sub(light, "diffuse", "0.8 0.8 0.8 1")
    _sub(light, "specular", "0.2 0.2 0.2 1")
    _sub(light, "direction", "-0.5 0.1 -0.9")
    if ground_plane:
        w.append(model_element([Plane("ground", Transform.identity(), np.array([100.0, 100.0]))], "ground_plane"))
    w.append(model)
    return ET.ElementTree(root)


def write_sdf(path: str | Path, obstacles: Sequence[Obstacle], **kwargs: object) -> Path:
    """Write ``sdf_document(obstacles, **kwargs)`` as indented UTF-8 XML."""
    tree = sdf_document(obstacles, **kwargs)  # type: ignore[arg-type]
    ET.indent(tree, space="  ")
    out = Path(path)
    tree.write(out, encoding="utf-8", xml_declaration=True)
    with open(out, "a", encoding="utf-8") as fh:
        fh.write("\n")
    return out
