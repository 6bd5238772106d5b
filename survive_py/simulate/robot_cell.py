"""The simulated robot cell: a tracker on a robot flange visiting ``calibrate samples`` stops.

Frames (``T_a_b`` maps b into a; metres, w-first quaternions): the robot base ``base`` (the cell
frame), the flange ``tool``, the tracker's tracking-reference frame ``tracker`` (the frame its
``modelPoints`` are in, which tracking reports), and the simulator's ``world``.  The scene states
``X = T_tool_tracker`` (the mount) and ``Y = T_base_world`` (where the tracking world sits in the
cell); the tracker then is at ``T_world_tracker(i) = Y^-1 T_base_tool(i) X`` at stop ``i``.

Timeline (capture time ``t`` in seconds, as the trajectories): the robot reaches stop ``i`` at
``t_i = start_s + i (move_s + dwell_s)``, stays there ``dwell_s`` (the flange rings on arrival: the
``robot`` trajectory's settle, ``settle_*``), then moves for ``move_s`` (minimum jerk) to the next
stop.  The robot's tool pose differs from the commanded (logged) one by its repeatability,
``repeatability_mm`` (RMS length of the position error) and ``repeatability_deg`` (RMS angle).

Scene keys (``[trajectory]`` with ``kind = "cell"``; all optional)::

    stops = 40                      # number of robot stops
    sample_seed = 0                 # calibrate samples --seed
    start_s = 0.6                   # arrival at the first stop (capture time)
    move_s = 1.2
    dwell_s = 2.5
    settle_hz / settle_damping / settle_amplitude_m   # as kind = "robot"
    T_tool_tracker = [x, y, z, qw, qx, qy, qz]         # X
    T_base_world = [x, y, z, qw, qx, qy, qz]           # Y
    repeatability_mm = 0.02
    repeatability_deg = 0.002
    stop_kind = "samples"           # or "grid": a lattice of tracker positions (calibrate grid -c),
    grid_size_m = [0.5, 0.8, 0.5]   #   extent along base x, y, z
    grid_counts = [3, 4, 2]         #   points per axis (stops = their product)
    grid_center_m = [x, y, z]       #   in the base frame (default: where the world's (0, 0, 1) is)
    grid_quat = [qw, qx, qy, qz]    #   the tracker's orientation in the base frame

Outputs beside ``OUT.pcap.gz``: ``OUT.robot_log.csv`` (what the robot controller logs: one row per
stop, ``t_start_s,t_end_s,tool_x..tool_qz``; times are the pcap's packet time since its first
packet) and ``OUT.cell_truth.json`` (X, Y and every stop's true poses).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from solver.se3 import Transform, so3_exp

#: A mount 0.22 m out along the flange axis, turned about all three axes (as ``calibration.synthetic``).
DEFAULT_X = (-0.0694, -0.0161, 0.2229, 0.796083799, 0.186211202, -0.558633605, 0.139658401)
#: The tracking world in the cell: puts the default sample volume at world (0, 0, 1) m, the tracker's
#: +z toward stations above the +y side of the world.
DEFAULT_Y = (0.65014, 0.208757, 0.78788, 0.872251, 0.442515, 0.103694, -0.180572)

CELL_KEYS = ("stops", "sample_seed", "start_s", "move_s", "dwell_s", "T_tool_tracker", "T_base_world",
             "repeatability_mm", "repeatability_deg", "stop_kind", "grid_size_m", "grid_counts", "grid_center_m",
             "grid_quat")
#: The tracker facing the stations above the world's +y side, in the default cell's base frame.
DEFAULT_GRID_QUAT = (0.129342, 0.197424, 0.006301, 0.971728)


class CellSpecError(ValueError):
    """A ``kind = "cell"`` trajectory key that cannot be used (the message names it)."""


@dataclass(frozen=True)
class CellSpec:
    """The robot cell of a scene (see the module docstring); poses as ``Transform``."""

    stops: int
    sample_seed: int
    start_s: float
    move_s: float
    dwell_s: float
    T_tool_tracker: Transform
    T_base_world: Transform
    repeatability_mm: float
    repeatability_deg: float
    stop_kind: str = "samples"
    grid_size_m: tuple[float, float, float] = (0.5, 0.8, 0.5)
    grid_counts: tuple[int, int, int] = (3, 4, 2)
    grid_center_m: tuple[float, float, float] | None = None
    grid_quat: tuple[float, float, float, float] = DEFAULT_GRID_QUAT

    def commanded_tool_poses(self) -> list[Transform]:
        """The stops' commanded ``T_base_tool``: ``calibrate samples`` poses, or a lattice's."""
        if self.stop_kind == "samples":
            from calibration.sample_poses import generate_sample_poses

            return generate_sample_poses(self.stops, self.sample_seed)
        from calibration.evaluation import lattice_points, lattice_tool_poses

        c = self.grid_center_m
        if c is None:
            c = tuple(self.T_base_world.R[:, 2] + self.T_base_world.t)  # type: ignore[assignment]
        return lattice_tool_poses(lattice_points(self.grid_size_m, self.grid_counts, c), self.grid_quat,
                                  self.T_tool_tracker)

    def arrival_s(self) -> np.ndarray:
        """Capture time (s) the robot reaches each stop."""
        return self.start_s + np.arange(self.stops) * (self.move_s + self.dwell_s)

    @property
    def end_s(self) -> float:
        """Capture time (s) the last dwell ends."""
        return float(self.arrival_s()[-1] + self.dwell_s)


def _pose(v: Any, name: str) -> Transform:
    a = np.asarray(v, dtype=float).reshape(-1) if isinstance(v, (list, tuple)) else None
    if a is None or a.shape != (7,) or not np.all(np.isfinite(a)):
        raise CellSpecError(f"trajectory.{name} must be [x, y, z, qw, qx, qy, qz], got {v!r}")
    if abs(np.linalg.norm(a[3:]) - 1.0) > 1e-3:
        raise CellSpecError(f"trajectory.{name}: the quaternion must be of unit norm")
    return Transform.from_xyz_qwxyz(a)


def parse_cell(d: dict[str, Any]) -> CellSpec:
    """The cell keys of a ``[trajectory]`` table (defaults as in the module docstring)."""

    def num(key: str, default: float, positive: bool = True) -> float:
        v = float(d.get(key, default))
        if not math.isfinite(v) or (v <= 0 if positive else v < 0):
            raise CellSpecError(f"trajectory.{key} must be {'positive' if positive else 'non-negative'}, got {v}")
        return v

    def vec(key: str, n: int, default: Any) -> Any:
        v = d.get(key, default)
        if v is None:
            return None
        a = np.asarray(v, dtype=float).reshape(-1) if isinstance(v, (list, tuple)) else None
        if a is None or a.shape != (n,) or not np.all(np.isfinite(a)):
            raise CellSpecError(f"trajectory.{key} must be a list of {n} numbers, got {v!r}")
        return tuple(float(x) for x in a)

    unknown = sorted(k for k in d if k not in CELL_KEYS + ("kind", "settle_hz", "settle_damping", "settle_amplitude_m"))
    if unknown:
        raise CellSpecError(f"trajectory: unknown key(s) {', '.join(unknown)} for kind = 'cell' "
                            f"(known: {', '.join(CELL_KEYS)}, settle_hz, settle_damping, settle_amplitude_m)")
    kind = str(d.get("stop_kind", "samples"))
    if kind not in ("samples", "grid"):
        raise CellSpecError(f"trajectory.stop_kind must be 'samples' or 'grid', got {kind!r}")
    counts = tuple(int(c) for c in vec("grid_counts", 3, (3, 4, 2)))
    if min(counts) < 1:
        raise CellSpecError(f"trajectory.grid_counts must be positive, got {counts}")
    stops = int(d.get("stops", 40)) if kind == "samples" else int(np.prod(counts))
    if stops < 3:
        raise CellSpecError(f"trajectory.stops must be at least 3, got {stops}")
    q = vec("grid_quat", 4, DEFAULT_GRID_QUAT)
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise CellSpecError("trajectory.grid_quat must be a unit quaternion (qw, qx, qy, qz)")
    return CellSpec(stops, int(d.get("sample_seed", 0)), num("start_s", 0.6), num("move_s", 1.2), num("dwell_s", 2.5),
                    _pose(d.get("T_tool_tracker", list(DEFAULT_X)), "T_tool_tracker"),
                    _pose(d.get("T_base_world", list(DEFAULT_Y)), "T_base_world"),
                    num("repeatability_mm", 0.02, False), num("repeatability_deg", 0.002, False), kind,
                    vec("grid_size_m", 3, (0.5, 0.8, 0.5)), counts,  # type: ignore[arg-type]
                    vec("grid_center_m", 3, None), q)


@dataclass(frozen=True)
class CellStops:
    """Per stop: the commanded tool pose (logged), the true tool pose, the true tracker pose in the world."""

    commanded: list[Transform]
    tool: list[Transform]
    tracker_world: list[Transform]


def cell_stops(spec: CellSpec, seed: int) -> CellStops:
    """The stops: ``calibrate samples`` poses (``sample_seed``), the robot's repeatability drawn from ``seed``."""
    rng = np.random.default_rng([seed, 0xCE11])
    cmd = spec.commanded_tool_poses()
    s_p = spec.repeatability_mm * 1e-3 / math.sqrt(3.0)
    s_r = math.radians(spec.repeatability_deg) / math.sqrt(3.0)
    tool = [Transform(A.R @ so3_exp(rng.normal(0.0, s_r, 3)), A.t + rng.normal(0.0, s_p, 3)) for A in cmd]
    Yi = spec.T_base_world.inverse()
    world = [Yi @ A @ spec.T_tool_tracker for A in tool]
    return CellStops(cmd, tool, world)


def robot_log_path(out_pcap: str | Path) -> Path:
    """``OUT.robot_log.csv`` beside ``OUT.pcap.gz``."""
    return Path(_stem(out_pcap) + ".robot_log.csv")


def cell_truth_path(out_pcap: str | Path) -> Path:
    """``OUT.cell_truth.json`` beside ``OUT.pcap.gz``."""
    return Path(_stem(out_pcap) + ".cell_truth.json")


def _stem(out_pcap: str | Path) -> str:
    s = str(out_pcap)
    for suf in (".pcap.gz", ".pcap"):
        if s.endswith(suf):
            return s[: -len(suf)]
    return s


def _row(T: Transform) -> list[float]:
    return [round(float(v), 9) for v in T.as_xyz_qwxyz()]


def write_cell_outputs(out_pcap: str | Path, spec: CellSpec, stops: CellStops, host_offset_s: float,
                       settle: dict[str, float]) -> tuple[Path, Path]:
    """Write the robot log and ``cell_truth.json``.  ``host_offset_s`` turns capture time into the pcap's
    packet time since its first packet (``t_host = t + host_offset_s``)."""
    arrive = spec.arrival_s() + host_offset_s
    log = robot_log_path(out_pcap)
    lines = ["t_start_s,t_end_s,tool_x,tool_y,tool_z,tool_qw,tool_qx,tool_qy,tool_qz"]
    for t0, A in zip(arrive, stops.commanded, strict=True):
        lines.append(f"{t0:.6f},{t0 + spec.dwell_s:.6f}," + ",".join(f"{v:.9f}" for v in A.as_xyz_qwxyz()))
    log.write_text("\n".join(lines) + "\n")
    truth = cell_truth_path(out_pcap)
    doc = {
        "format": "survive-py cell truth v1",
        "frames": {"X": "T_tool_tracker", "Y": "T_base_world (the simulator's world)",
                   "tracker": "the device's tracking-reference (modelPoints) frame"},
        "X": _row(spec.T_tool_tracker),
        "Y": _row(spec.T_base_world),
        "host_offset_s": round(host_offset_s, 9),
        "timing": {"start_s": spec.start_s, "move_s": spec.move_s, "dwell_s": spec.dwell_s, **settle},
        "repeatability": {"mm": spec.repeatability_mm, "deg": spec.repeatability_deg},
        "stop_kind": spec.stop_kind,
        "sample_seed": spec.sample_seed,
        "stops": [{"t_start_s": round(float(t0), 6), "t_end_s": round(float(t0 + spec.dwell_s), 6),
                   "tool_commanded": _row(c), "tool": _row(a), "tracker_world": _row(b)}
                  for t0, c, a, b in zip(arrive, stops.commanded, stops.tool, stops.tracker_world, strict=True)],
    }
    truth.write_text(json.dumps(doc, indent=1) + "\n")
    return log, truth
