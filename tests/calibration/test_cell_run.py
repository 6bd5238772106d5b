"""``calibrate cell`` end to end on the bundled robot-cell scene (captures/scenes/cell.toml), and the
stop pairing / leaving out of ``calibration.cell_run`` against the scene's truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from calibration.cell_run import calibrate_cell
from calibration.robot_log import RobotStop, read_robot_log
from solver.se3 import Transform
from survive_py.commands.calibrate import calibrate


def _pose(v: list[float]) -> Transform:
    return Transform.from_xyz_qwxyz(np.array(v, dtype=float))


def _cell_frame_errors(Y: Transform, trackers: list[Transform], truth: dict) -> tuple[float, float]:
    """RMS over the stops of ``Y T_world_tracker`` against the truth ``T_base_tool X`` (m, rad)."""
    X = _pose(truth["X"])
    e = [((Y @ B).distance_to(_pose(st["tool"]) @ X), (Y @ B).rotation_angle_to(_pose(st["tool"]) @ X))
         for B, st in zip(trackers, truth["stops"], strict=True)]
    return tuple(float(np.sqrt(np.mean(np.square(c)))) for c in zip(*e))  # type: ignore[return-value]


def test_calibrate_cell_end_to_end(cell_capture: Path, cell_truth: dict, tmp_path: Path) -> None:
    log = cell_capture.parent / "cell.robot_log.csv"
    rep = tmp_path / "report"
    r = CliRunner().invoke(calibrate, ["cell", str(cell_capture), "--robot-log", str(log), "--json", "-o", str(rep)])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    X = _pose([doc["X"][k] for k in ("x", "y", "z", "qw", "qx", "qy", "qz")])
    X_true = _pose(cell_truth["X"])
    assert X.distance_to(X_true) < 0.15e-3
    assert math.degrees(X.rotation_angle_to(X_true)) < 0.025
    stops = doc["stops"]
    assert len(stops) == len(cell_truth["stops"]) == 8
    assert all(s["used"] for s in stops) and doc["n_stops"] == 8
    for s, st in zip(stops, cell_truth["stops"], strict=True):
        assert set(s) >= {"t_start_s", "t_end_s", "tracker", "samples", "excluded_hits", "used"}
        assert (s["t_start_s"], s["t_end_s"]) == (st["t_start_s"], st["t_end_s"])
        assert s["samples"] >= 40 and s["excluded_hits"] >= 0
    Y = _pose([doc["Y"][k] for k in ("x", "y", "z", "qw", "qx", "qy", "qz")])
    trackers = [_pose([s["tracker"][k] for k in ("x", "y", "z", "qw", "qx", "qy", "qz")]) for s in stops]
    e_pos, e_rot = _cell_frame_errors(Y, trackers, cell_truth)
    assert e_pos < 0.3e-3 and math.degrees(e_rot) < 0.025
    assert 0.0 < doc["residual"] < 0.3e-3
    for name in ("calibration.json", "samples.csv", "stops.csv", "stations.json"):
        assert (rep / name).stat().st_size > 0
    for name in ("residuals.png", "histogram.png"):
        assert (rep / name).read_bytes()[:4] == b"\x89PNG"
    # evaluation from a capture, in the calibration's world (its stations): here the same stops again
    r = CliRunner().invoke(calibrate, ["evaluate", str(cell_capture), "--robot-log", str(log), "-c",
                                       str(rep / "calibration.json"), "--load-stations", str(rep / "stations.json"),
                                       "--json", "--plot", str(tmp_path / "grid.png")])
    assert r.exit_code == 0, r.output
    ev = json.loads(r.stdout)
    assert ev["n"] == 8 and ev["left_out"] == []
    assert max(ev["std_m"]) < 0.5e-3 and max(ev["max_abs_m"]) < 0.5e-3
    assert (tmp_path / "grid.png").read_bytes()[:4] == b"\x89PNG"
    # the report's calibration feeds the other commands; its samples give the same X through handeye
    r = CliRunner().invoke(calibrate, ["handeye", str(rep / "samples.csv"), "--json"])
    assert r.exit_code == 0
    X2 = _pose([json.loads(r.stdout)["X"][k] for k in ("x", "y", "z", "qw", "qx", "qy", "qz")])
    assert X2.distance_to(X_true) < 0.3e-3


def test_rows_without_times_pair_with_the_dwells(cell_tracked, cell_capture: Path, cell_truth: dict) -> None:
    log = read_robot_log(cell_capture.parent / "cell.robot_log.csv")
    untimed = [RobotStop(s.line, None, None, s.T_base_tool) for s in log]
    res = calibrate_cell(cell_tracked, untimed)
    assert [s.used for s in res.stops] == [True] * 8
    for s, st in zip(res.stops, cell_truth["stops"], strict=True):  # each row got its own stop's dwell
        assert s.t_start_s is not None and s.t_end_s is not None
        assert s.t_start_s < st["t_end_s"] and s.t_end_s > st["t_start_s"]
    e_pos, e_rot = _cell_frame_errors(res.Y, [s.tracker for s in res.stops], cell_truth)  # type: ignore[misc]
    assert e_pos < 0.3e-3 and math.degrees(e_rot) < 0.025


def test_stops_without_usable_data_are_left_out_with_a_reason(cell_tracked, cell_capture: Path) -> None:
    log = read_robot_log(cell_capture.parent / "cell.robot_log.csv")
    s3 = log[3]
    move_t0 = log[3].t_end_s + 0.05  # type: ignore[operator]
    bad = [*log,
           RobotStop(90, 1000.0, 1002.0, s3.T_base_tool),  # after the capture: no data
           RobotStop(91, move_t0, move_t0 + 0.8, s3.T_base_tool)]  # while the robot moves to the next stop
    bad.sort(key=lambda s: s.t_start_s)  # type: ignore[arg-type, return-value]
    res = calibrate_cell(cell_tracked, bad)
    why = {s.line: s.reason for s in res.stops if not s.used}
    assert set(why) == {90, 91}
    assert why[90].startswith("missing:") and why[91].startswith("moving:")
    assert len(res.used) == 8


def test_xb_on_request(cell_tracked, cell_capture: Path, cell_truth: dict) -> None:
    res = calibrate_cell(cell_tracked, read_robot_log(cell_capture.parent / "cell.robot_log.csv"), method="xb")
    assert res.method == "AX=XB"
    assert res.X.distance_to(_pose(cell_truth["X"])) < 0.3e-3


def test_a_log_that_is_not_this_captures_is_refused(cell_tracked, cell_capture: Path) -> None:
    import pytest

    from calibration.errors import InconsistentDataError

    log = read_robot_log(cell_capture.parent / "cell.robot_log.csv")
    poses = [s.T_base_tool for s in log]
    shuffled = [RobotStop(s.line, s.t_start_s, s.t_end_s, poses[(k + 3) % len(poses)]) for k, s in enumerate(log)]
    with pytest.raises(InconsistentDataError, match="differ from the robot's"):
        calibrate_cell(cell_tracked, shuffled)


def test_a_station_move_during_a_dwell_leaves_that_stop_out(cell_tracked, cell_capture: Path) -> None:
    import dataclasses

    from survive_py.tracking.tracking_events import TrackingEvent

    log = read_robot_log(cell_capture.parent / "cell.robot_log.csv")
    tp = cell_tracked
    t_mid = 0.5 * (log[4].t_start_s + log[4].t_end_s)  # type: ignore[operator]
    tc = int(tp.clock.timecode(t_mid))
    moved = TrackingEvent("station_moved", tc, lighthouse=5, shift_m=0.03, rotation_deg=0.1)
    res = calibrate_cell(dataclasses.replace(tp, events=(moved,)), log)
    why = {s.index: s.reason for s in res.stops if not s.used}
    assert list(why) == [4] and why[4].startswith("unhealthy: station_moved") and "lighthouse 5" in why[4]
