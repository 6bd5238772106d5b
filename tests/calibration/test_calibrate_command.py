"""``survive-py calibrate ...`` end to end on files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from calibration.pose_io import SAMPLE_COLUMNS, pose_from_dict, read_pose_list, write_pose_list, write_samples
from calibration.synthetic import SyntheticCell, pose_error, simulate_cell
from solver.se3 import Transform, so3_exp
from survive_py.commands.calibrate import calibrate


def _run(*args: str) -> tuple[int, str]:
    """Invoke ``survive-py calibrate ARGS`` (the group itself; its registration is tested below)."""
    assert args[0] == "calibrate"
    r = CliRunner().invoke(calibrate, list(args[1:]))
    return r.exit_code, r.output


def test_handeye_json_recovers_x_and_y(tmp_path: Path, paper_cell: SyntheticCell) -> None:
    p = tmp_path / "samples.csv"
    write_samples(p, paper_cell.T_base_tool, paper_cell.T_world_tracker)
    code, out = _run("calibrate", "handeye", str(p), "--json", "-o", str(tmp_path / "cal.json"))
    assert code == 0, out
    doc = json.loads(out)
    assert set(doc) >= {"X", "Y", "residual"}
    assert set(doc["X"]) == {"x", "y", "z", "qw", "qx", "qy", "qz"}
    X, Y = pose_from_dict(doc["X"], "X"), pose_from_dict(doc["Y"], "Y")
    assert pose_error(X, paper_cell.T_tool_tracker)[0] < 0.3e-3
    assert pose_error(Y, paper_cell.T_base_world)[0] < 1e-3
    for A, B in zip(paper_cell.T_base_tool, paper_cell.T_world_tracker, strict=True):  # A X = Y B
        assert (A @ X).distance_to(Y @ B) < 2e-3
    assert 0.1e-3 < doc["residual"] < 0.6e-3
    assert json.loads((tmp_path / "cal.json").read_text())["X"] == doc["X"]
    code, out = _run("calibrate", "handeye", str(p), "--method", "xb", "--pairs", "consecutive", "--json")
    assert code == 0, out
    assert pose_error(pose_from_dict(json.loads(out)["X"], "X"), paper_cell.T_tool_tracker)[0] < 0.5e-3
    code, out = _run("calibrate", "handeye", str(p))
    assert code == 0 and "X = T_tool_tracker" in out and "1-sigma X" in out


def test_handeye_refuses_bad_files(tmp_path: Path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text("a,b,c\n1,2,3\n")
    code, out = _run("calibrate", "handeye", str(p))
    assert code == 1 and "PoseFileError" in out and "tool_qw" in out
    c = simulate_cell(n_stops=2, seed=0)
    write_samples(p, c.T_base_tool, c.T_world_tracker)
    code, out = _run("calibrate", "handeye", str(p))
    assert code == 1 and "InsufficientDataError" in out
    A = [Transform(so3_exp([0, 0, a]), np.array([a, 0.0, 1.0])) for a in (0.1, 0.5, 0.9, 1.3)]
    write_samples(p, A, A)
    code, out = _run("calibrate", "handeye", str(p))
    assert code == 1 and "DegenerateMotionError" in out and "parallel" in out
    rows = p.read_text().splitlines()
    p.write_text(rows[0] + "\n" + rows[1].replace(rows[1].split(",")[3], "0.5", 1) + "\n")
    code, out = _run("calibrate", "handeye", str(p))
    assert code == 1 and "InvalidPoseError" in out and "norm" in out


def test_samples_are_deterministic_and_well_formed(tmp_path: Path) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.json"
    assert _run("calibrate", "samples", "-n", "51", "--seed", "4", "-o", str(a))[0] == 0
    assert _run("calibrate", "samples", "-n", "51", "--seed", "4", "-o", str(b))[0] == 0
    pa, pb = read_pose_list(a), read_pose_list(b)
    assert len(pa) == 51 and all(x.distance_to(y) < 1e-8 for x, y in zip(pa, pb, strict=True))
    assert next(csv.reader(a.open())) == ["x", "y", "z", "qw", "qx", "qy", "qz"]
    code, out = _run("calibrate", "samples", "-n", "3", "--r-m", "2", "1")
    assert code == 1 and "r_range_m" in out


def test_evaluate_grid_apply_pivot_average(tmp_path: Path) -> None:
    c = simulate_cell(n_stops=30, seed=5)
    cal = tmp_path / "cal.json"
    write_samples(tmp_path / "s.csv", c.T_base_tool, c.T_world_tracker)
    assert _run("calibrate", "handeye", str(tmp_path / "s.csv"), "--json", "-o", str(cal))[0] == 0

    # the paper's lattice of tracker positions, with the tool poses to command
    code, _ = _run("calibrate", "grid", "--center-m", "0.6", "-0.5", "1.2", "-c", str(cal), "-o", str(tmp_path / "g.csv"))
    assert code == 0
    A = read_pose_list(tmp_path / "g.csv")
    assert len(A) == 84
    B = [c.T_base_world.inverse() @ a @ c.T_tool_tracker for a in A]
    write_samples(tmp_path / "stops.csv", A, B)
    code, out = _run("calibrate", "evaluate", str(tmp_path / "stops.csv"), "-c", str(cal), "--json",
                     "--plot", str(tmp_path / "h.png"))
    assert code == 0, out
    ev = json.loads(out)
    assert ev["n"] == 84 and max(ev["max_abs_m"]) < 2e-3  # only the calibration's own error remains
    assert (tmp_path / "h.png").read_bytes()[:4] == b"\x89PNG"

    # streaming into the cell frame keeps extra columns
    track = tmp_path / "track.csv"
    track.write_text("time,x,y,z,qw,qx,qy,qz\n" + "".join(
        f"{k * 0.1:.1f},{B[k].t[0]},{B[k].t[1]},{B[k].t[2]},{','.join(str(v) for v in B[k].quat)}\n" for k in range(3)))
    code, out = _run("calibrate", "apply", str(track), "-c", str(cal))
    assert code == 0, out
    rows = list(csv.DictReader(out.splitlines()))
    assert [r["time"] for r in rows] == ["0.0", "0.1", "0.2"]
    for r, a in zip(rows, A[:3], strict=True):
        expected = a @ c.T_tool_tracker
        assert np.linalg.norm([float(r[k]) - v for k, v in zip("xyz", expected.t, strict=True)]) < 2e-3

    # pivot calibration and averaging
    tip, piv = np.array([0.0, 0.01, 0.12]), np.array([1.0, 1.0, 0.0])
    rng = np.random.default_rng(0)
    probe = [Transform(R, piv - R @ tip) for R in (so3_exp(rng.normal(0, 0.4, 3)) for _ in range(8))]
    write_pose_list(tmp_path / "probe.csv", probe)
    code, out = _run("calibrate", "pivot", str(tmp_path / "probe.csv"), "--json")
    assert code == 0 and np.allclose(json.loads(out)["tip_offset_m"], tip, atol=1e-8)
    write_pose_list(tmp_path / "still.json", [probe[0]] * 5)
    code, out = _run("calibrate", "average", str(tmp_path / "still.json"), "--json")
    assert code == 0 and np.allclose([json.loads(out)[k] for k in "xyz"], probe[0].t, atol=1e-8)


def test_samples_header_matches_the_issue() -> None:
    assert ",".join(SAMPLE_COLUMNS) == ("tool_x,tool_y,tool_z,tool_qw,tool_qx,tool_qy,tool_qz,"
                                        "tracker_x,tracker_y,tracker_z,tracker_qw,tracker_qx,tracker_qy,tracker_qz")


def test_registered_in_the_survive_py_cli() -> None:
    from survive_py.cli import main

    r = CliRunner().invoke(main, ["calibrate", "--help"])
    assert r.exit_code == 0 and "handeye" in r.output and "samples" in r.output
    r = CliRunner().invoke(main, ["scene", "--help"])
    assert r.exit_code == 0 and "SCENE" in r.output
