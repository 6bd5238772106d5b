"""Pose-list, sample and calibration files: round trips and clear errors on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calibration.errors import InvalidPoseError, PoseFileError
from calibration.pose_io import (
    SAMPLE_COLUMNS,
    iter_pose_rows,
    read_calibration,
    read_pose_list,
    read_samples,
    write_pose_list,
    write_samples,
)
from calibration.synthetic import SyntheticCell
from solver.se3 import Transform, so3_exp


def _same(a: list, b: list, tol: float = 1e-8) -> bool:
    return all(x.distance_to(y) < tol and x.rotation_angle_to(y) < tol for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("name", ["samples.csv", "samples.json"])
def test_samples_round_trip(tmp_path: Path, exact_cell: SyntheticCell, name: str) -> None:
    p = tmp_path / name
    write_samples(p, exact_cell.T_base_tool, exact_cell.T_world_tracker)
    A, B = read_samples(p)
    assert _same(A, exact_cell.T_base_tool) and _same(B, exact_cell.T_world_tracker)
    if name.endswith(".csv"):
        assert p.read_text().splitlines()[0] == ",".join(SAMPLE_COLUMNS)


@pytest.mark.parametrize("name", ["poses.csv", "poses.json"])
def test_pose_list_round_trip(tmp_path: Path, exact_cell: SyntheticCell, name: str) -> None:
    p = tmp_path / name
    write_pose_list(p, exact_cell.T_base_tool, frame="base")
    assert _same(read_pose_list(p), exact_cell.T_base_tool)


def test_extra_columns_are_kept_when_streaming(tmp_path: Path) -> None:
    p = tmp_path / "track.csv"
    p.write_text("time,device,x,y,z,qw,qx,qy,qz\n0.5,T1,1,2,3,1,0,0,0\n")
    (row, T), = list(iter_pose_rows(p))
    assert row["device"] == "T1" and np.allclose(T.t, [1, 2, 3])


def test_wrong_header(tmp_path: Path) -> None:
    p = tmp_path / "s.csv"
    p.write_text("tool_x,tool_y,tool_z,qw,qx,qy,qz\n1,2,3,1,0,0,0\n")
    with pytest.raises(PoseFileError, match="header lacks.*tool_qw"):
        read_samples(p)
    p.write_text("")
    with pytest.raises(PoseFileError, match="empty"):
        read_samples(p)


def _sample_row(values: list[str]) -> str:
    return ",".join(SAMPLE_COLUMNS) + "\n" + ",".join(values) + "\n"


def test_nan_and_non_unit_quaternions(tmp_path: Path) -> None:
    good = ["0.1", "0.2", "1.0", "1", "0", "0", "0"]
    p = tmp_path / "s.csv"
    p.write_text(_sample_row(good + ["1", "2", "3", "0.5", "0.5", "0", "0"]))
    with pytest.raises(InvalidPoseError, match="line 2 \\(tracker\\).*norm 0.707"):
        read_samples(p)
    p.write_text(_sample_row(good + ["nan", "2", "3", "1", "0", "0", "0"]))
    with pytest.raises(InvalidPoseError, match="NaN"):
        read_samples(p)
    p.write_text(_sample_row(good + ["x", "2", "3", "1", "0", "0", "0"]))
    with pytest.raises(PoseFileError, match="non-numeric"):
        read_samples(p)
    p.write_text(_sample_row(good[:6]))
    with pytest.raises(PoseFileError, match="fields"):
        read_samples(p)


def test_bad_json(tmp_path: Path) -> None:
    p = tmp_path / "c.json"
    p.write_text("{not json")
    with pytest.raises(PoseFileError, match="JSON"):
        read_calibration(p)
    p.write_text('{"X": {"x": 0, "y": 0, "z": 0, "qw": 1, "qx": 0, "qy": 0, "qz": 0}}')
    with pytest.raises(PoseFileError, match="\"Y\""):
        read_calibration(p)
    p.write_text('[{"tool": {"x": 0}}]')
    with pytest.raises(PoseFileError):
        read_samples(p)
    with pytest.raises(PoseFileError, match="cannot open"):
        read_samples(tmp_path / "missing.csv")


def test_one_reader_for_csv_jsonl_and_json(tmp_path) -> None:
    from calibration.pose_io import iter_pose_file, read_poses

    T = Transform(so3_exp([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0]))
    vals = dict(zip(("x", "y", "z", "qw", "qx", "qy", "qz"), (float(v) for v in T.as_xyz_qwxyz())))
    (tmp_path / "p.csv").write_text("t,x,y,z,qw,qx,qy,qz\n1," + ",".join(str(v) for v in vals.values())
                                    + "\n2,,,,,,,\n")
    (tmp_path / "p.jsonl").write_text(json.dumps({"t": 1, **vals}) + "\n\n" + json.dumps({"t": 2, "x": None}) + "\n")
    (tmp_path / "p.json").write_text(json.dumps({"poses": [{"t": 1, **vals}, {"t": 2}]}))
    for name, fmt in (("p.csv", "csv"), ("p.jsonl", "jsonl"), ("p.json", "json")):
        rows = list(iter_pose_file(tmp_path / name))
        assert [r.pose is None for r in rows] == [False, True] and {r.format for r in rows} == {fmt}
        assert rows[0].pose.distance_to(T) < 1e-9 and str(rows[0].fields["t"]) == "1"
        poses, skipped = read_poses(tmp_path / name)
        assert len(poses) == 1 and skipped == 1
    (tmp_path / "half.jsonl").write_text(json.dumps({"x": 1.0, "y": 2.0}) + "\n")
    with pytest.raises(PoseFileError, match="half.jsonl line 1: pose value"):
        list(iter_pose_file(tmp_path / "half.jsonl"))
    (tmp_path / "wrong.csv").write_text(json.dumps({"t": 1, **vals}) + "\n")
    with pytest.raises(PoseFileError, match="looks like JSON lines"):
        list(iter_pose_file(tmp_path / "wrong.csv"))
