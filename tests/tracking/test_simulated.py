"""Accuracy through the full ``track`` pipeline on simulated captures (``survive-py simulate``):
65 urad timing noise, two stations 2-4 m away, a wired 2018 tracker; errors against the simulator's
truth in the tracker's own world (see ``simhelp``).  The stations' calibrations are given by a
calibration-only stations file so the 4 s captures need not wait for the OOTX frames; the station
poses are solved from the capture.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simhelp import calibration_file_from_truth, evaluate, load_truth, rms, simulate
from solver.station_config import load_stations
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture

REPO = Path(__file__).resolve().parents[2]


def _track(tmp_path: Path, scene: str, duration: float):
    cap = simulate((REPO / "captures" / "scenes" / scene).read_text(), tmp_path / scene.replace(".toml", ".pcap.gz"),
                   duration)
    loaded = load_stations(calibration_file_from_truth(cap, tmp_path / "cal.json"))
    p, recs = track_capture(cap, TrackOptions(), loaded)
    return p, recs, evaluate(p, recs, load_truth(cap))


def test_lh2_static_stations_and_device(tmp_path):
    p, recs, a = _track(tmp_path, "lh2-static.toml", 8.0)
    assert a.statuses.get("ok", 0) >= 0.95 * len(recs)
    assert set(a.station_err_m) == {0, 5}
    for k in a.station_err_m:
        assert a.station_err_m[k] < 2e-3 and a.station_err_deg[k] < 0.05, (k, a.station_err_m, a.station_err_deg)
    assert rms(a.pos_err_m) < 1e-3 and rms(a.rot_err_deg) < 0.1, (rms(a.pos_err_m), rms(a.rot_err_deg))


@pytest.mark.xfail(strict=True, reason="LH1 sim, 4 s / 6 sensors per station: station error 2-4 mm, 0.04-0.08 deg "
                   "(bound 2 mm, 0.05 deg); device 0.34 mm / 0.077 deg passes")
def test_lh1_static_stations(tmp_path):
    _, _, a = _track(tmp_path, "lh1-static.toml", 4.0)
    assert all(a.station_err_m[k] < 2e-3 and a.station_err_deg[k] < 0.05 for k in a.station_err_m), \
        (a.station_err_m, a.station_err_deg)


LH1_MOVE_SCENE = """
# Two LH1 stations 3-3.5 m away; a wired 2018 tracker still for 1.5 s (the geometry), then two
# minimum-jerk moves of ~0.28 m in 1 s each (peak 0.57 m/s).
[capture]
duration_s = 3.5
device = "tracker-wired"
seed = 31
clock_start_ticks = 4_244_000_000

[[station]]
generation = 1
mode = "B"
position = [2.2, 1.6, 2.3]
look_at = [0.0, 0.0, 1.0]

[[station]]
generation = 1
mode = "C"
position = [-2.0, 1.9, 2.2]
look_at = [0.0, 0.0, 1.0]

[device]
serial = "LHR-5EED0102"

[trajectory]
kind = "waypoints"

[[trajectory.waypoint]]
t = 0.0
position = [0.0, 0.0, 1.0]
face_toward = [0.1, 1.75, 2.25]
dwell_s = 1.5

[[trajectory.waypoint]]
t = 2.5
position = [0.25, 0.1, 1.1]
face_toward = [0.3, 1.75, 2.25]
dwell_s = 0.0

[[trajectory.waypoint]]
t = 3.5
position = [-0.02, 0.0, 1.0]
face_toward = [0.0, 1.75, 2.25]
dwell_s = 0.0
"""


def test_lh1_moving_half_metre_per_second(tmp_path):
    """Issue #5: LH1 at ~0.5 m/s under 3 mm RMS.  Consecutive LH1 windows share three of their four
    sweeps; the still test once took those identical angles for a still device, so a moving device
    was solved every other window as "still" without motion compensation (~11 ms lag, 6 mm at
    0.5 m/s)."""
    cap = simulate(LH1_MOVE_SCENE, tmp_path / "lh1-move.pcap.gz")
    loaded = load_stations(calibration_file_from_truth(cap, tmp_path / "cal.json"))
    p, recs = track_capture(cap, TrackOptions(), loaded)
    a = evaluate(p, recs, load_truth(cap))
    assert a.statuses.get("ok", 0) >= 0.95 * len(recs), a.statuses
    fast = a.speed_m_s > 0.4
    moving = a.speed_m_s > 0.05
    assert fast.sum() >= 30 and moving.sum() >= 80, (fast.sum(), moving.sum())
    assert rms(a.pos_err_m[fast]) < 3e-3, rms(a.pos_err_m[fast])
    assert rms(a.pos_err_m[moving]) < 3e-3, rms(a.pos_err_m[moving])
    ok = [r for r in recs if r.ok]
    assert not any(r.message.startswith("still") for r, s in zip(ok, a.speed_m_s) if s > 0.2)
