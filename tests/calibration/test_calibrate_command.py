"""``survive-py calibrate ...`` end to end on files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from calibration.pose_io import (
    SAMPLE_COLUMNS,
    pose_from_dict,
    read_pose_list,
    write_pose_list,
    write_samples,
)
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


# --- the pieces of the pipeline, usable on their own ------------------------------------------------


def _track_rows(B: list[Transform]) -> list[dict]:
    """Rows as 'survive-py track' writes them: a failed solve between the poses."""
    rows: list[dict] = []
    for k, T in enumerate(B):
        x, y, z, qw, qx, qy, qz = (float(v) for v in T.as_xyz_qwxyz())
        rows.append({"timecode": 1000 + k, "device": "T20", "x": x, "y": y, "z": z, "qw": qw, "qx": qx, "qy": qy,
                     "qz": qz, "status": "ok"})
        if k == 0:
            rows.append({"timecode": 1000, "device": "T20", **{c: None for c in ["x", "y", "z", "qw", "qx", "qy", "qz"]},
                         "status": "no_usable_station"})
    return rows


def test_apply_skips_rows_without_a_pose_in_csv_and_jsonl(tmp_path: Path) -> None:
    c = simulate_cell(n_stops=10, seed=6)
    cal = tmp_path / "cal.json"
    write_samples(tmp_path / "s.csv", c.T_base_tool, c.T_world_tracker)
    assert _run("calibrate", "handeye", str(tmp_path / "s.csv"), "--json", "-o", str(cal))[0] == 0
    B = c.T_world_tracker[:3]
    rows = _track_rows(B)
    jl = tmp_path / "poses.jsonl"
    jl.write_text("".join(json.dumps(r) + "\n" for r in rows))
    cs = tmp_path / "poses.csv"
    with cs.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if v is None else v for k, v in r.items()})
    for src, out_name in ((cs, "cell.csv"), (jl, "cell.jsonl")):
        out = tmp_path / out_name
        r = CliRunner().invoke(calibrate, ["apply", str(src), "-c", str(cal), "-o", str(out)])
        assert r.exit_code == 0, r.output
        assert "3 poses written, 1 rows without a pose left out" in r.output
        got = (list(csv.DictReader(out.open())) if out_name.endswith(".csv")
               else [json.loads(line) for line in out.read_text().splitlines()])
        assert [int(g["timecode"]) for g in got] == [1000, 1001, 1002] and {g["status"] for g in got} == {"ok"}
        for g, a in zip(got, c.T_base_tool[:3], strict=True):  # Y B = A X, to the calibration's accuracy
            assert np.linalg.norm([float(g[k]) - v for k, v in zip("xyz", (a @ c.T_tool_tracker).t, strict=True)]) < 2e-3


def test_pose_file_mistakes_give_one_short_line(tmp_path: Path) -> None:
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"X": dict(zip(["x", "y", "z", "qw", "qx", "qy", "qz"], [0, 0, 0, 1, 0, 0, 0])),
                               "Y": dict(zip(["x", "y", "z", "qw", "qx", "qy", "qz"], [0, 0, 0, 1, 0, 0, 0]))}))
    big = tmp_path / "poses.jsonl"
    big.write_text("".join(json.dumps({"x": 0.1 * k, "note": "n" * 200}) + "\n" for k in range(200)))
    r = CliRunner().invoke(calibrate, ["apply", str(big), "-c", str(cal), "-o", str(tmp_path / "o.jsonl")])
    assert r.exit_code == 1 and len(r.output) < 300 and "line 1" in r.output and "missing" in r.output
    assert not (tmp_path / "o.jsonl").exists()  # nothing half-written
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"x": 1}\n{not json\n')
    r = CliRunner().invoke(calibrate, ["apply", str(bad), "-c", str(cal)])
    assert r.exit_code == 1 and "line" in r.output and len(r.output) < 300
    quoted = tmp_path / "q.csv"
    quoted.write_text('"x,y,z,qw,qx,qy,qz"\n"0,0,0,1,0,0,0"\n')
    r = CliRunner().invoke(calibrate, ["average", str(quoted)])
    assert r.exit_code == 1 and "one quoted field" in r.output


def test_output_paths_are_checked_before_the_work(tmp_path: Path) -> None:
    c = simulate_cell(n_stops=10, seed=6)
    write_samples(tmp_path / "s.csv", c.T_base_tool, c.T_world_tracker)
    nowhere = tmp_path / "no" / "such"
    for args in (["handeye", str(tmp_path / "s.csv"), "-o", str(nowhere / "cal.json")],
                 ["evaluate", str(tmp_path / "s.csv"), "-c", str(tmp_path / "cal.json"), "--plot", str(nowhere / "h.png")],
                 ["average", str(tmp_path / "s.csv"), "-o", str(nowhere / "a.csv")],
                 ["apply", str(tmp_path / "s.csv"), "-c", str(tmp_path / "cal.json"), "-o", str(nowhere / "a.csv")],
                 ["cell", str(tmp_path / "s.csv"), "--robot-log", str(tmp_path / "s.csv"), "-o", str(nowhere / "rep")]):
        r = CliRunner().invoke(calibrate, args)
        assert r.exit_code != 0 and r.exception is None or isinstance(r.exception, SystemExit), (args, r.output)
        lines = r.output.strip().splitlines()
        assert len(lines) == 1 and "does not exist" in lines[0], (args, r.output)


def test_average_writes_a_samples_row(tmp_path: Path) -> None:
    c = simulate_cell(n_stops=2, seed=1)
    out = tmp_path / "samples.csv"
    for k in range(2):
        still = tmp_path / f"stop{k}.jsonl"
        still.write_text("".join(json.dumps(r) + "\n" for r in _track_rows([c.T_world_tracker[k]] * 4)))
        tool = [str(v) for v in c.T_base_tool[k].as_xyz_qwxyz()]
        r = CliRunner().invoke(calibrate, ["average", str(still), "--tool", *tool, "-o", str(out), "--append"])
        assert r.exit_code == 0, r.output
        assert "4 samples, 0 dropped, 1 rows without a pose" in r.output
    from calibration.pose_io import read_samples

    A, B = read_samples(out)
    assert len(A) == 2
    for a, b, ta, tb in zip(A, B, c.T_base_tool, c.T_world_tracker, strict=True):
        assert a.distance_to(ta) < 1e-8 and b.distance_to(tb) < 1e-8
