"""IMU samples at full scale (clipped) are flagged on both the columnar replay path and the live
path, and reach the fusion estimator with their flags (``tracker_pipeline.saturated_axes``).

The accuracy on a clipping scene is in ``test_fusion_estimator.py`` (``lh2-flick``); here: which
axes count as clipped, and that one event at a time (``TrackerPipeline.run``, the live path) flags
the same samples as the replay of the same capture.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from survive_py.tracking.tracker_pipeline import SATURATED_COUNT, TrackerPipeline, TrackOptions, saturated_axes

SCENES = Path(__file__).resolve().parents[2] / "captures" / "scenes"


def test_saturated_axes_flags_each_axis():
    raw = np.array([[0, 0, 0, 0, 0, 0],
                    [SATURATED_COUNT, 10, -5, 0, 0, 0],  # accelerometer x at + full scale
                    [0, -32768, 0, 0, 0, 0],  # accelerometer y at - full scale
                    [0, 0, 0, 0, 0, -32767],  # gyroscope z (some sensors clip symmetrically)
                    [32766, -32766, 0, 32766, 0, -32766]],  # one count short: not clipped
                   np.int16)
    expect = np.zeros((5, 6), bool)
    expect[1, 0] = expect[2, 1] = expect[3, 5] = True
    np.testing.assert_array_equal(saturated_axes(raw), expect)
    assert saturated_axes(None) is None


def test_live_path_flags_the_clipped_samples_the_replay_flags():
    path = SCENES / "lh2-flick.pcap.gz"  # the first flick (2.8-2.92 s) clips the accelerometer
    counts = []
    for live in (False, True):
        pipe, cap = TrackerPipeline.from_capture(path, TrackOptions(max_seconds=3.5))
        list(pipe.run(cap.events()) if live else pipe.run_capture(cap))
        d = pipe.devices["T20"]
        counts.append((d.imu_saturated, d.estimator.stats.get("imu_clipped", 0)))
    (replay_seen, replay_fused), (live_seen, live_fused) = counts
    assert replay_seen >= 10, counts
    assert live_seen == replay_seen and live_fused == replay_fused == replay_seen, counts
