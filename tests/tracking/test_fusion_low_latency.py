"""The fusion estimator's live output (``FusionOptions(output="low_latency")``, ``track --low-latency``,
``track --live``) on the committed robot scenes, against the simulator's truth.

What a live user gets: each keyframe right after its update (``filtered``) and an IMU prediction at
every IMU sample after the newest keyframe (``predicted``), in the order the data allow (a keyframe
at a sweep's last hit is published when the sweep closes, after the IMU samples of those few
milliseconds were predicted: each status is in time order, the two interleave).  Errors as in
``test_fusion_estimator`` (``simhelp.trajectory_errors``: best rigid alignment, per status).

Bounds, about 1.5x what this tree measures (printed with ``-s``): filtered RMS <= 0.5 mm, max <= 5
mm, orientation RMS <= 0.08 deg; predicted RMS <= 0.6 mm, max <= 6 mm; through the 0.25 s without
light (13.0-13.25 s) a filtered pose at least every 35 ms and a prediction every IMU sample (4 ms),
within 1 mm of the truth; every filtered record with its covariance, every record with a finite
velocity.  (The issue's prototype: 1.25 mm RMS, 9 mm max for the newest keyframe.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simhelp import load_truth, trajectory_errors
from survive_py.tracking.fusion_estimator import FusionOptions
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture

SCENES_DIR = Path(__file__).resolve().parents[2] / "captures" / "scenes"
DARK = (13.0, 13.25)


@pytest.fixture(scope="module", params=["lh2-robot", "lh1-robot"])
def live(request):
    path = SCENES_DIR / f"{request.param}.pcap.gz"
    _, recs = track_capture(path, TrackOptions(fusion=FusionOptions(output="low_latency")))
    truth = load_truth(path)
    f = [r for r in recs if r.status == "filtered"]
    p = [r for r in recs if r.status == "predicted"]
    return request.param, recs, f, p, trajectory_errors(f, truth), trajectory_errors(p, truth)


def test_live_output_is_filtered_keyframes_and_predictions_in_time_order(live):
    scene, recs, f, p, _, _ = live
    assert {r.status for r in recs} == {"filtered", "predicted"}, {r.status for r in recs}
    assert len(f) > 40 * 16 and len(p) > 3 * len(f), (len(f), len(p))
    for rs in (f, p):
        tc = np.array([r.timecode for r in rs], np.int64)
        assert np.all(np.diff(tc) > 0), scene
    assert all(r.covariance is not None for r in f)
    assert all(r.velocity_world is not None and np.all(np.isfinite(r.velocity_world)) for r in f + p)


def test_live_poses_against_the_truth(live):
    scene, _, _, _, ef, ep = live
    fig = {"filtered_rms_mm": ef.pos_rms_m * 1e3, "filtered_max_mm": float(ef.pos_err_m.max()) * 1e3,
           "filtered_rot_rms_deg": float(np.sqrt(np.mean(ef.rot_err_deg ** 2))),
           "predicted_rms_mm": ep.pos_rms_m * 1e3, "predicted_max_mm": float(ep.pos_err_m.max()) * 1e3}
    print(scene, {k: round(v, 4) for k, v in fig.items()})
    assert fig["filtered_rms_mm"] <= 0.5 and fig["filtered_max_mm"] <= 5.0, fig
    assert fig["filtered_rot_rms_deg"] <= 0.08, fig
    assert fig["predicted_rms_mm"] <= 0.6 and fig["predicted_max_mm"] <= 6.0, fig


def test_live_poses_through_the_dark_gap(live):
    scene, _, _, _, ef, ep = live
    win = (DARK[0] - 0.1, DARK[1] + 0.1)
    tf = ef.time_s[(ef.time_s > win[0]) & (ef.time_s < win[1])]
    mp = (ep.time_s > win[0]) & (ep.time_s < win[1])
    gap = (ep.time_s > DARK[0]) & (ep.time_s < DARK[1])
    fig = {"filtered_spacing_ms": float(np.diff(tf).max()) * 1e3,
           "predicted_spacing_ms": float(np.diff(ep.time_s[mp]).max()) * 1e3,
           "gap_max_mm": float(ep.pos_err_m[gap].max()) * 1e3}
    print(scene, "dark gap", {k: round(v, 3) for k, v in fig.items()})
    assert fig["filtered_spacing_ms"] <= 35 and fig["predicted_spacing_ms"] <= 5, fig
    assert fig["gap_max_mm"] <= 1.0, fig
