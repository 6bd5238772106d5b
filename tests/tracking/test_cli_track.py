"""``survive-py track``: column layout, statuses, stations file, the bundled default."""

from __future__ import annotations

import csv
import json

from click.testing import CliRunner

from survive_py.cli import main
from survive_py.tracking.pose_record import POSE_STATUSES
from survive_py.tracking.pose_output import CSV_COLUMNS, POSE_COLUMNS
from tests.conftest import shared_capture


def test_track_default_capture_writes_a_status_per_solve(tmp_path):
    import numpy as np

    out = tmp_path / "poses.csv"
    res = CliRunner().invoke(main, ["track", "-o", str(out), "--stations", str(tmp_path / "st.json")])
    assert res.exit_code == 0, res.output
    rows = list(csv.reader(out.open()))
    assert tuple(rows[0]) == CSV_COLUMNS and tuple(rows[0][:9]) == POSE_COLUMNS
    recs = [dict(zip(rows[0], r)) for r in rows[1:]]
    assert len(recs) > 500  # the simulated static LH2 scene: about 50 solves a second for 9.5 s
    ok = [r for r in recs if r["status"] in POSE_STATUSES]
    assert len(ok) > 0.95 * len(recs)
    for r in recs:  # every row is a pose or a clear reason
        assert (r["x"] != "") == (r["status"] in POSE_STATUSES)
    xyz = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in ok])
    assert xyz.std(axis=0).max() < 1e-3  # a static device: sub-millimetre jitter
    stations = json.loads((tmp_path / "st.json").read_text())
    assert sorted(s["lighthouse"] for s in stations) == [0, 5]


def test_track_jsonl_and_stations_on_a_real_capture(tmp_path):
    cap = shared_capture("lh2_test_cal.pcap.gz")
    out = tmp_path / "poses.jsonl"
    st = tmp_path / "stations.json"
    res = CliRunner().invoke(main, ["track", str(cap), "-o", str(out), "--stations", str(st), "--max-seconds", "1.5",
                                    "--save-stations", str(tmp_path / "cfg.json")])
    assert res.exit_code == 0, res.output
    recs = [json.loads(line) for line in out.open()]
    ok = [r for r in recs if r["status"] in POSE_STATUSES]
    assert len(ok) > 0.9 * len(recs)
    r = [r for r in ok if r["measurements_used"]][-1]  # the last pose with light of its own
    assert abs(r["qw"] ** 2 + r["qx"] ** 2 + r["qy"] ** 2 + r["qz"] ** 2 - 1) < 1e-9
    assert len(r["cov_tangent"]) == 6 and r["cov_pos_xx"] > 0
    assert set(r["stations"]) == {"6", "10"}
    stations = json.loads(st.read_text())
    assert {s["lighthouse"] for s in stations} == {6, 10}
    assert all(set(s) >= {"lighthouse", "id", "x", "y", "z", "qw", "qx", "qy", "qz"} for s in stations)
    # the saved stations file reloads and tracks with its poses
    res2 = CliRunner().invoke(main, ["track", str(cap), "-o", str(tmp_path / "p2.csv"), "--max-seconds", "1.0",
                                     "--load-stations", str(tmp_path / "cfg.json"), "--geometry", "file"])
    assert res2.exit_code == 0, res2.output
    rows = list(csv.DictReader((tmp_path / "p2.csv").open()))
    assert sum(r["status"] in POSE_STATUSES for r in rows) > 0.9 * len(rows)


def test_every_pose_column_is_documented():
    """docs/tracking.md's pose table names every CSV column (singly, as a comma group like `x,y,z`, or
    as a covariance range like `cov_pos_xx..zz`), and the JSONL-only `cov_tangent`."""
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "tracking.md").read_text()
    table = doc[doc.index("## Output: poses"):doc.index("## Output: stations")]
    names: set[str] = set()
    for line in table.splitlines():
        if not line.startswith("| `"):
            continue
        cell = line.split("|")[1]
        for part in re.split(r"[`, ]+", cell):
            m = re.fullmatch(r"(cov_(?:pos|rot))_xx\.\.zz", part)
            if m:
                names.update(f"{m.group(1)}_{n}" for n in ("xx", "xy", "xz", "yy", "yz", "zz"))
            elif part:
                names.add(part)
    missing = [c for c in CSV_COLUMNS if c not in names]
    assert not missing, missing
    assert "cov_tangent" in table
