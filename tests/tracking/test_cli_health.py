"""``survive-py health`` on every shared capture and the bundled one, ``track --hits`` and
``calibrate average --hits``."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from survive_py.cli import main
from survive_py.tracking.hit_classifier import FLAG_NAMES, REASON_NAMES
from survive_py.tracking.hit_log import read_hits_csv
from survive_py.tracking.tracking_events import EVENT_KINDS
from tests.conftest import SHARED_CAPTURES

REPO = Path(__file__).resolve().parents[2]
SHARED = sorted(p.name for p in SHARED_CAPTURES.glob("*.gz") if ".pcap" in p.name or ".rec" in p.name) \
    if SHARED_CAPTURES.is_dir() else []


def _check_health_dir(out: Path) -> dict:
    rep = json.loads((out / "health.json").read_text())
    assert {"stations", "devices", "events", "hits", "flagged", "maps"} <= set(rep)
    for e in rep["events"]:
        assert e["kind"] in EVENT_KINDS and isinstance(e["timecode"], int)
    for st in rep["stations"]:
        assert {"lighthouse", "hits", "flagged", "flagged_share", "reflective_regions", "ootx", "sensors"} <= set(st)
    for png in rep["maps"].values():
        assert (out / png).stat().st_size > 5000, png
    assert len(rep["maps"]) == sum(1 for s in rep["stations"] if s["hits"])
    assert (out / "summary.txt").read_text().strip()
    return rep


@pytest.mark.skipif(not SHARED, reason=f"real captures not found at {SHARED_CAPTURES}")
@pytest.mark.parametrize("name", SHARED)
def test_health_on_every_shared_capture(name, tmp_path):
    out = tmp_path / "h"
    res = CliRunner().invoke(main, ["health", str(SHARED_CAPTURES / name), "-o", str(out), "--decode-only",
                                    "--max-seconds", "4"])
    assert res.exit_code == 0, res.output
    rep = _check_health_dir(out)
    assert rep["mode"] == "decode-only"
    if rep["hits"]:
        assert sum(d["hits"] for d in rep["devices"]) == rep["hits"]
        assert all(d["hit_rate_hz"] is None or d["hit_rate_hz"] > 0 for d in rep["devices"])


def test_health_tracked_on_the_bundled_capture(tmp_path):
    """The default capture (static LH2, 9.5 s, no faults): nothing flagged, poses throughout, a stable
    fit per station, the fusion IMU bias and gravity tilt, no events."""
    out = tmp_path / "h"
    res = CliRunner().invoke(main, ["health", "-o", str(out)])
    assert res.exit_code == 0, res.output
    rep = _check_health_dir(out)
    assert rep["mode"] == "track"
    assert rep["flagged_share"] < 0.001
    assert sorted(s["lighthouse"] for s in rep["stations"]) == [0, 5]
    for st in rep["stations"]:
        ps = st["pose_stability"]
        assert len(ps["bins"]) >= 3 and ps["median_rms_rad"] < 1e-3
        assert st["ootx"]["status"] == "decoded" and st["reflective_regions"] == []
    (d,) = rep["devices"]
    assert d["poses"]["with_pose"] > 0.95 * d["poses"]["records"]
    assert len(d["imu_bias"]["gyro_rad_s"]) == 3 and d["gravity_tilt_deg"] < 0.5
    assert rep["events"] == []
    H = read_hits_csv(out / "hits.csv")
    assert len(H["timecode"]) == rep["hits"]


def test_health_errors_are_one_line(tmp_path):
    r = CliRunner().invoke(main, ["health", "-o", str(tmp_path / "no" / "such" / "dir")])
    assert r.exit_code == 1 and "does not exist" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["health", str(tmp_path / "missing.pcap.gz"), "-o", str(tmp_path / "h")])
    assert r.exit_code != 0 and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["health", "-o", str(tmp_path / "h"), "--max-seconds", "-1"])
    assert r.exit_code == 2


def test_track_hits_file(tmp_path):
    cap = REPO / "captures" / "scenes" / "lh2-reflections.pcap.gz"
    hits = tmp_path / "hits.csv"
    res = CliRunner().invoke(main, ["track", str(cap), "-o", str(tmp_path / "p.csv"), "--hits", str(hits)])
    assert res.exit_code == 0, res.output
    header = next(csv.reader(hits.open()))
    assert header[:7] == ["timecode", "device", "lighthouse", "sensor", "axis", "angle", "flag"]
    H = read_hits_csv(hits)
    assert set(H["flag"]) <= set(FLAG_NAMES) and set(H["reason"]) <= set(REASON_NAMES)
    assert np.all(np.diff(H["timecode"]) >= 0)
    n_angles = sum(1 for _ in __import__("survive_py.pipeline", fromlist=["x"]).open_capture(cap).events(["angle"]))
    assert len(H["timecode"]) == n_angles  # every decoded angle, one row each
    share = np.mean(H["flag"] != "ok")
    assert 0.1 < share < 0.3  # the scene's mirrors and spurious hits: ~17 %
    assert "hits: ok" in res.output
    r = CliRunner().invoke(main, ["track", str(cap), "--hits", str(tmp_path / "no" / "h.csv")])
    assert r.exit_code == 1 and "--hits" in r.output and "does not exist" in r.output


def test_calibrate_average_leaves_out_flagged_windows(tmp_path):
    """Poses of the static default capture; a hits file in which the hits of the first 100 samples'
    windows are all flagged: those samples are left out, and the output says so."""
    poses, hits = tmp_path / "p.csv", tmp_path / "h.csv"
    res = CliRunner().invoke(main, ["track", "-o", str(poses), "--hits", str(hits), "--ok-only"])
    assert res.exit_code == 0, res.output
    rows = list(csv.DictReader(poses.open()))
    H = list(csv.DictReader(hits.open()))
    cut = int(rows[99]["timecode"])
    for h in H:
        if int(h["timecode"]) <= cut:
            h["flag"], h["reason"] = "reflection", "region"
    with (tmp_path / "h2.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(H[0]))
        w.writeheader()
        w.writerows(H)
    n_flag = sum(1 for h in H if h["flag"] != "ok")
    r = CliRunner().invoke(main, ["calibrate", "average", str(poses), "--hits", str(tmp_path / "h2.csv"), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["samples_read"] == len(rows) and d["flagged_windows"] == 100 and d["n"] == len(rows) - 100
    assert 0 < d["flagged_hits"] <= n_flag
    r = CliRunner().invoke(main, ["calibrate", "average", str(poses), "--hits", str(hits)])
    assert r.exit_code == 0 and "left out: 0 flagged hits" in r.output and "0 samples with more" in r.output
    r = CliRunner().invoke(main, ["calibrate", "average", str(poses), "--hits", str(poses)])
    assert r.exit_code == 1 and "track --hits" in r.output and "Traceback" not in r.output
