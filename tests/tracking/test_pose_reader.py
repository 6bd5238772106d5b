"""survive_py.tracking.pose_reader: what PoseWriter writes reads back to the same records (CSV and
JSONL); bad rows are left out with a warning naming the line; a file that is no pose file raises."""

from __future__ import annotations

import io
import warnings

import numpy as np
import pytest

from solver.se3 import Transform
from survive_py.tracking.pose_output import PoseWriter
from survive_py.tracking.pose_reader import PoseFileError, PoseFileWarning, read_poses
from survive_py.tracking.pose_record import PoseRecord


def _records():
    rng = np.random.default_rng(3)
    out = []
    for i in range(20):
        q = rng.normal(size=4)
        T = Transform.from_quat(q / np.linalg.norm(q), rng.normal(size=3))
        A = rng.normal(size=(6, 6))
        C = A @ A.T * 1e-6
        pc = T.R @ C[3:6, 3:6] @ T.R.T
        out.append(PoseRecord("T20" if i % 2 else "WM0", 48_000_000 + 960_000 * i, "filtered", True, T, C, pc,
                              velocity_world=rng.normal(size=3), angular_velocity_body=rng.normal(size=3),
                              estimator="fusion"))
    out.insert(5, PoseRecord.failed("T20", 50_000_000, "lost", "no light", estimator="fusion"))
    return out


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_written_records_read_back(tmp_path, fmt):
    recs = _records()
    path = tmp_path / f"p.{fmt}"
    with path.open("w", newline="") as f:
        w = PoseWriter(f, fmt)
        for r in recs:
            w.write(r)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rows = list(read_poses(path))
    assert [(r.device, r.timecode, r.status) for r in rows] == [(r.device, r.timecode, r.status) for r in recs]
    for row, rec in zip(rows, recs):
        if not rec.ok:
            assert row.T_world_device is None and row.velocity_world is None
            continue
        assert np.abs(row.T_world_device.t - rec.T_world_device.t).max() < 1e-15
        assert np.abs(row.T_world_device.R - rec.T_world_device.R).max() < 1e-12
        assert np.allclose(row.cov_position_world, rec.position_covariance_world, rtol=1e-12, atol=0)
        assert np.allclose(row.cov_rotation_body, rec.covariance[0:3, 0:3], rtol=1e-12, atol=0)
        assert np.allclose(row.velocity_world, rec.velocity_world) and np.allclose(row.angular_velocity_body,
                                                                                   rec.angular_velocity_body)
        if fmt == "jsonl":
            assert np.allclose(row.cov_tangent, rec.covariance, rtol=1e-12, atol=0)
        else:
            assert row.cov_tangent is None


def test_bad_rows_are_left_out_with_their_line(tmp_path):
    recs = _records()
    buf = io.StringIO()
    w = PoseWriter(buf, "csv")
    for r in recs[:4]:
        w.write(r)
    lines = buf.getvalue().splitlines()
    cells = lines[2].split(",")
    cells[5] = "0"
    cells[6] = cells[7] = cells[8] = "0"  # a zero quaternion
    lines[2] = ",".join(cells)
    lines.insert(3, "1,2,3")  # a short row
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = list(read_poses(path))
    msgs = [str(c.message) for c in caught if issubclass(c.category, PoseFileWarning)]
    assert len(rows) == 3 and len(msgs) == 2
    assert "bad.csv:3" in msgs[0] and "quaternion" in msgs[0]
    assert "bad.csv:4" in msgs[1] and "fields" in msgs[1]


def test_a_file_that_is_no_pose_file_raises(tmp_path):
    cases = {"empty.csv": "", "other.csv": "a,b,c\n1,2,3\n", "other.jsonl": '{"a": 1}\n'}
    for name, text in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(PoseFileError, match=name):
            list(read_poses(p))
    b = tmp_path / "bin.csv"
    b.write_bytes(b"\x1f\x8b\x08\x00\xff\xfe")
    with pytest.raises(PoseFileError, match="UTF-8"):
        list(read_poses(b))
    with pytest.raises(PoseFileError, match="missing"):
        list(read_poses(tmp_path / "missing.csv"))
