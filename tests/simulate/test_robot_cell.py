"""The robot-cell scene kind (survive_py.simulate.robot_cell): the tracker goes where the robot and the
stated X and Y put it, the robot log says what the controller commanded and when, and the bundled
scene's files are what the scene gives."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from sim_helpers import SCENES

from calibration.sample_poses import generate_sample_poses
from solver.se3 import Transform
from survive_py.simulate.robot_cell import cell_stops
from survive_py.simulate.scene import SceneError, load_scene, parse_scene
from survive_py.simulate.trajectory import build_trajectory
from survive_py.simulate.truth import read_csv


def _pose(v) -> Transform:
    return Transform.from_xyz_qwxyz(np.asarray(v, dtype=float))


def test_stops_follow_the_robot_and_the_stated_x_and_y() -> None:
    sc = load_scene(SCENES / "cell.toml")
    spec = sc.trajectory.cell
    assert spec is not None and spec.stops == 8
    stops = cell_stops(spec, sc.seed)
    cmd = generate_sample_poses(8, spec.sample_seed)  # what `calibrate samples -n 8 --seed 0` gives
    traj = build_trajectory(sc.trajectory, np.random.default_rng(0))
    arrive = spec.arrival_s()
    assert sc.duration_s == pytest.approx(arrive[-1] + spec.dwell_s + 0.5)
    for i, (c, A, B) in enumerate(zip(stops.commanded, stops.tool, stops.tracker_world, strict=True)):
        assert c.distance_to(cmd[i]) < 1e-12 and c.rotation_angle_to(cmd[i]) < 1e-12
        assert 0 < A.distance_to(c) < 0.2e-3 and A.rotation_angle_to(c) < math.radians(0.02)  # repeatability
        assert (spec.T_base_world @ B).distance_to(A @ spec.T_tool_tracker) < 1e-12  # A X = Y B
        # the tracker's trajectory holds that pose once the ringing has died down, until it leaves
        p, R = traj.pose(np.linspace(arrive[i] + 0.8, arrive[i] + spec.dwell_s, 20))
        assert np.abs(p - B.t).max() < 5e-6
        assert np.abs(R - B.R).max() < 1e-9


def test_bundled_robot_log_and_truth_match_the_scene() -> None:
    sc = load_scene(SCENES / "cell.toml")
    spec = sc.trajectory.cell
    stops = cell_stops(spec, sc.seed)
    truth = json.loads((SCENES / "cell.cell_truth.json").read_text())
    rows = list(csv.DictReader((SCENES / "cell.robot_log.csv").open()))
    assert len(rows) == len(truth["stops"]) == 8
    off = truth["host_offset_s"]
    assert -0.01 < off < 0.0  # the first packet is the first IMU report, a USB latency after t = 0
    for r, st, t0, c, A in zip(rows, truth["stops"], spec.arrival_s(), stops.commanded, stops.tool, strict=True):
        assert float(r["t_start_s"]) == pytest.approx(t0 + off, abs=1e-6)
        assert float(r["t_end_s"]) == pytest.approx(t0 + off + spec.dwell_s, abs=1e-6)
        logged = _pose([float(r[f"tool_{k}"]) for k in ("x", "y", "z", "qw", "qx", "qy", "qz")])
        assert logged.distance_to(c) < 1e-8
        assert _pose(st["tool"]).distance_to(A) < 1e-8
    assert _pose(truth["X"]).distance_to(spec.T_tool_tracker) < 1e-9
    # the capture's own truth (the tracker's pose at every IMU sample) sits at the stops during the dwells
    tr = read_csv(SCENES / "cell.truth.csv")
    t = (tr["timecode"] - tr["timecode"][0]) / 48e6
    for st, t0 in zip(truth["stops"], spec.arrival_s(), strict=True):
        k = np.flatnonzero((t > t0 + 0.8) & (t < t0 + spec.dwell_s))
        assert k.size > 100
        assert np.abs(tr["p"][k] - _pose(st["tracker_world"]).t).max() < 5e-6


@pytest.mark.parametrize("extra, msg", [
    ({"stops": 2}, "at least 3"),
    ({"dwell_s": -1.0}, "dwell_s must be positive"),
    ({"T_tool_tracker": [0, 0, 0, 2, 0, 0, 0]}, "unit norm"),
    ({"stop_kind": "spiral"}, "stop_kind"),
    ({"stosp": 3}, "unknown key"),
    ({"waypoint": [{"t": 0}]}, "leave out"),
])
def test_bad_cell_keys(extra: dict, msg: str) -> None:
    doc = {"station": [{"generation": 2, "position": [2, 1.5, 2.2]}], "trajectory": {"kind": "cell", **extra}}
    with pytest.raises(SceneError, match=msg):
        parse_scene(doc)


def test_grid_stops_put_the_tracker_on_a_lattice() -> None:
    doc = {"station": [{"generation": 2, "position": [2, 1.5, 2.2]}],
           "trajectory": {"kind": "cell", "stop_kind": "grid", "grid_counts": [2, 3, 2], "repeatability_mm": 0.0,
                          "repeatability_deg": 0.0}}
    sc = parse_scene(doc)
    spec = sc.trajectory.cell
    stops = cell_stops(spec, sc.seed)
    assert spec.stops == 12
    T = [A @ spec.T_tool_tracker for A in stops.tool]  # T_base_tracker
    P = np.array([x.t for x in T])
    assert sorted({round(v, 9) for v in P[:, 0]}) == pytest.approx(sorted({P[0, 0], P[-1, 0]}))
    assert np.ptp(P, axis=0) == pytest.approx(spec.grid_size_m, abs=1e-9)
    assert max(x.rotation_angle_to(T[0]) for x in T) < 1e-9  # one orientation for every stop
