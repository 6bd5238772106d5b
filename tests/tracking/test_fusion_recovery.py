"""The fusion estimator across a dark gap longer than it may carry on the IMU alone.

A robot scene (captures/scenes/lh2-robot.toml, cut to 10 s) loses all light from 4.0 s to 5.5 s,
during its second stop.  The estimator carries the pose on the IMU for ``max_dark_s`` (1 s), then
says ``lost`` (no pose), and starts again from the per-sweep PnP solve when light returns: every
record keeps a status, no pose is reported for the dark beyond 1 s, and after the light returns
the poses are back within a millimetre of the truth, in the same world (one rigid alignment of the
whole run, before and after the gap).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simhelp import calibration_file_from_truth, load_truth, simulate, trajectory_errors
from solver.station_config import load_stations
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    scene = (REPO / "captures" / "scenes" / "lh2-robot.toml").read_text()
    head, _, _ = scene.partition("[[fault]]")
    scene = head + '[[fault]]\nkind = "tracking_loss"\nstart_s = 4.0\nend_s = 5.5\n'
    tmp = tmp_path_factory.mktemp("recovery")
    cap = simulate(scene, tmp / "lh2-dark.pcap.gz", duration_s=10.0)
    loaded = load_stations(calibration_file_from_truth(cap, tmp / "cal.json"))
    p, recs = track_capture(cap, TrackOptions(), loaded)
    return p, recs, load_truth(cap)


def test_lost_after_the_imu_may_not_carry_on_and_back_after(run):
    p, recs, truth = run
    t0 = int(truth.timecode[0])
    t = np.array([(r.timecode - t0) / 48e6 for r in recs])
    statuses = [r.status for r in recs]
    assert "lost" in statuses
    lost_at = t[statuses.index("lost")]
    assert 4.9 < lost_at < 5.2, lost_at  # 1 s after the last light
    posed = np.array([r.ok for r in recs])
    assert not np.any(posed & (t > lost_at) & (t < 5.5)), "a pose reported in the dark beyond max_dark_s"
    assert np.any(posed & (t > 5.5) & (t < 5.8)), "no pose soon after the light returned"
    assert p.devices["T20"].estimator.stats["resets"] == 1


def test_one_world_before_and_after_the_gap(run):
    _, recs, truth = run
    e = trajectory_errors(recs, truth)
    before, after = e.time_s < 4.0, e.time_s > 5.8
    assert before.sum() > 100 and after.sum() > 100
    assert e.pos_err_m[before].max() < 2e-3, e.pos_err_m[before].max()
    assert e.pos_err_m[after].max() < 1e-3, e.pos_err_m[after].max()  # re-acquired without a jump
