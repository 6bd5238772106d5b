"""``survive_py.tracking.pose_output``: a CSV row is built straight from the record (the hot path)
and says, cell for cell, what the record's JSON dict says (floats as their shortest round trip,
None and non-finite values empty, per-station and per-reason values joined as documented)."""

from __future__ import annotations

import io
import json

import numpy as np

from solver.se3 import Transform
from survive_py.tracking.pose_output import CSV_COLUMNS, PoseWriter, csv_row, record_dict
from survive_py.tracking.pose_record import PoseRecord


def _records() -> list[PoseRecord]:
    A = np.arange(36.0).reshape(6, 6) * 1e-9
    return [
        PoseRecord("T20", 48_000_123, "ok", True, Transform.from_quat([0.9, 0.1, -0.3, 0.2], [0.1, -2, 3]),
                   A + A.T, np.diag([1e-8, 2e-8, 3e-8]), 6.5e-5, 40, 42, {0: 12, 1: 10}, {0: 6e-5, 1: float("nan")},
                   {"gated": 2, "non_finite_angle": 1}, {3: "no calibration yet"}, "", np.array([0.1, np.inf, -0.3]),
                   np.array([1.0, -2.0, 0.5]), "fusion"),
        PoseRecord.failed("WM1", 5, "too_few_measurements", "3 sensors", 3),
        PoseRecord("T20", 7, "imu_only", True, Transform.identity(), velocity_world=np.zeros(3), estimator="fusion"),
    ]


def _cell(column: str, d: dict) -> str:
    v = d[column]
    if column == "stations":
        return ";".join(f"{k}:{s['sensors']}:{'' if s['rms_rad'] is None else format(s['rms_rad'], '.4e')}"
                        for k, s in v.items())
    if column in ("dropped", "skipped"):
        return ";".join(f"{k}:{n}" for k, n in v.items())
    return "" if v is None else (repr(v) if isinstance(v, float) else str(v))


def test_a_csv_row_says_what_the_json_dict_says():
    for r in _records():
        d = record_dict(r)
        row = [str(c) for c in csv_row(r)]
        assert len(row) == len(CSV_COLUMNS)
        assert row == [_cell(c, d) for c in CSV_COLUMNS], r.status


def test_the_writer_writes_the_header_then_one_line_per_record():
    buf = io.StringIO()
    w = PoseWriter(buf, "csv")
    for r in _records():
        w.write(r)
    lines = buf.getvalue().splitlines()
    assert lines[0] == ",".join(CSV_COLUMNS) and len(lines) == 4 and w.count == 3
    assert lines[1].split(",")[CSV_COLUMNS.index("vy")] == ""  # a non-finite velocity is left empty
    buf = io.StringIO()
    w = PoseWriter(buf, "jsonl")
    w.write(_records()[1])
    assert json.loads(buf.getvalue())["status"] == "too_few_measurements"
