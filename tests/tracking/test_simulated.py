"""Accuracy through the full ``track`` pipeline on simulated captures (``survive-py simulate``):
65 urad timing noise, two stations 2-4 m away, a wired 2018 tracker; errors against the simulator's
truth in the tracker's own world, anchored on the solved device pose, and after the best rigid
alignment of stations and device ("fair"; see ``simhelp``).  The stations' calibrations are given by a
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
        assert a.station_err_fair_m[k] < 2e-3 and a.station_err_fair_deg[k] < 0.05, \
            (k, a.station_err_fair_m, a.station_err_fair_deg)
    assert rms(a.pos_err_m) < 1e-3 and rms(a.rot_err_deg) < 0.1, (rms(a.pos_err_m), rms(a.rot_err_deg))


def test_lh1_static_stations(tmp_path):
    """Issue #5 for LH1 (4 s static capture, 8 sensors per station).  Measured fairly: the tracked
    world is aligned to the truth by the best rigid transform over both stations and the static
    device pose (``simhelp.best_rigid_alignment``); measured: 0.54 / 0.60 mm, 0.018 / 0.019 deg.

    The anchored figure (world fixed by the solved device pose, as tests/solver/test_geometry.py
    measures) is 2.6 / 1.4 mm, 0.048 / 0.028 deg: the solved device's own orientation relative to
    the stations (each station "orbiting" the device, ~0.7 mrad * 3 m) is charged to the stations.
    That is within the solve's own 1-sigma (0.060 deg, 3.2 mm; from only 4 s of LH1, ~120 sweep
    pairs per station on 8 sensors, vs 600 sweeps on 22 sensors in tests/solver/accuracy_report.py),
    not a pipeline loss: it is only bounded loosely here (and printed on failure)."""
    p, _, a = _track(tmp_path, "lh1-static.toml", 4.0)
    figures = dict(fair=(a.station_err_fair_m, a.station_err_fair_deg), anchored=(a.station_err_m, a.station_err_deg),
                   device0_fair=a.device0_err_fair)
    assert set(a.station_err_fair_m) == {0, 1}, figures
    assert all(a.station_err_fair_m[k] < 2e-3 and a.station_err_fair_deg[k] < 0.05 for k in (0, 1)), figures
    assert all(a.station_err_m[k] < 4e-3 and a.station_err_deg[k] < 0.1 for k in (0, 1)), figures
    # the merged static sample counts each hit once (windows share sweeps), so the reported
    # covariance is the right size for the anchored error
    geo = p.geometry
    d = geo.devices[geo.solved_from]
    windows = max(d.run, d.best_run, key=len)
    merged = geo._samples(d, windows, static=True)
    hits = {(s, x, n, t) for w in windows for s, x, n, t in zip(w.meas.station, w.meas.axis, w.meas.sensor,
                                                                  w.hit_timecode)}
    assert len(windows) <= geo.options.max_samples  # all windows used
    assert sum(len(g.meas) for g in merged) == len(hits) < sum(len(w.meas) for w in windows)
    for k in (0, 1):
        C = geo.solution.station_covariance[k]
        sd_m, sd_rad = np.sqrt(np.trace(C[3:, 3:])), np.sqrt(np.trace(C[:3, :3]))
        assert a.station_err_m[k] < 3 * sd_m, (k, sd_m, figures)
        assert a.station_err_deg[k] < 3 * np.degrees(sd_rad), (k, np.degrees(sd_rad), figures)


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
