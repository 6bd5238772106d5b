"""The fusion estimator on real captures (``../shared/captures``; skipped with a reason without them).

* flicks beyond the IMU's range: ``haagh-tracking.rec.gz`` (an Index controller, clipping IMU);
* fast real motion: ``index-yank-up-down.rec.gz`` (an Index HMD jerked up and down): a pose in at
  least 98 % of the 20 ms bins between the first and the last record, and fewer than 0.1 % of
  consecutive poses implying more than 10 m/s;
* several devices at once: ``WM1-wand.pcap.gz`` (LH1; Vive HMD, wired Index controller, RF wand):
  every device has a pose (``ok`` or ``imu_only``) in at least 95 % of its records, ``ok`` in at
  least 95 %;
* stationary jitter no worse than the per-sweep estimator's on the same stretch (``lh2_test_cal``,
  a controller at rest; ``lh1_test_cal.rec.gz``, an HMD and a controller at rest), jitter as the
  Bitcraze positioning dataset defines it: ``sqrt(mean |p_i - p_(i-1)|^2)`` over consecutive poses
  (both estimators show the same slow ~0.1 mm wander of the LH1 solution underneath).
"""

from __future__ import annotations

import numpy as np
import pytest

from survive_py.tracking.pose_record import POSE_STATUSES
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture
from tests.conftest import shared_capture

TICKS = 48e6


def _coverage_and_jumps(recs, bin_s=0.02, max_speed=10.0):
    ok = [r for r in recs if r.ok]
    tc = np.array([r.timecode for r in ok], np.int64)
    t0, t1 = min(r.timecode for r in recs), max(r.timecode for r in recs)
    bins = np.unique(((tc - t0) / TICKS / bin_s).astype(int))
    n_bins = int(np.floor((t1 - t0) / TICKS / bin_s)) + 1
    P = np.array([r.T_world_device.t for r in ok])
    v = np.linalg.norm(np.diff(P, axis=0), axis=1) / np.maximum(np.diff(tc) / TICKS, 1e-9)
    return len(bins) / n_bins, float(np.mean(v > max_speed)) if len(v) else 1.0


def test_fast_real_motion_is_held():
    p, recs = track_capture(shared_capture("index-yank-up-down.rec.gz"), TrackOptions())
    recs = [r for r in recs if r.device == "T20"]
    assert len(recs) > 300
    coverage, jumps = _coverage_and_jumps(recs)
    assert coverage >= 0.98, coverage  # measured 1.000
    assert jumps < 1e-3, jumps  # measured 0
    # it really is fast: the fused velocity reaches well over 1 m/s
    speed = max(np.linalg.norm(r.velocity_world) for r in recs if r.ok)
    assert speed > 1.0, speed
    # and the fused poses fit the light at speed: the IMU's relative error, learned from the light,
    # and its noise widened where it clipped keep a clipping, slightly mis-scaled IMU from pulling the
    # motion off it (2.9 mrad residual RMS above 0.5 m/s with neither; 0.47 mrad with the first;
    # measured 0.16 mrad with both, against ~0.2 mrad at walking speed)
    fast = [r.residual_rms_rad for r in recs if r.ok and r.measurements_used and np.linalg.norm(r.velocity_world) > 0.5]
    assert len(fast) > 30
    assert np.sqrt(np.mean(np.square(fast))) < 1.0e-3, np.sqrt(np.mean(np.square(fast)))
    assert p.devices["T20"].estimator.stats.get("imu_relative_error", 0) > 0


def test_flicks_beyond_the_imu_range_are_held_by_the_light():
    """haagh-tracking.rec.gz: an Index controller (KN1) flicked three times (~8 m/s for ~0.1 s); its
    accelerometer clips at 8 g and its gyroscope at 2000 deg/s.  The clipped samples are flagged and
    the IMU's noise widened along the clipped axes, so the light decides the motion: residual RMS
    above 2 m/s measured 0.56 mrad (4.5 mrad, up to 37 mrad per pose, when the clipped samples were
    left out and bridged at the IMU's usual weight)."""
    p, recs = track_capture(shared_capture("haagh-tracking.rec.gz"), TrackOptions())
    kn1 = [r for r in recs if r.device == "KN1"]
    assert p.devices["KN1"].estimator.stats.get("imu_clipped", 0) > 50
    coverage, _ = _coverage_and_jumps(kn1)
    assert coverage >= 0.98, coverage
    fast = [r.residual_rms_rad for r in kn1 if r.ok and r.measurements_used and np.linalg.norm(r.velocity_world) > 2.0]
    assert len(fast) >= 15, len(fast)
    assert np.sqrt(np.mean(np.square(fast))) < 1.5e-3, np.sqrt(np.mean(np.square(fast)))


def test_every_device_of_the_wm1_wand_capture_is_tracked():
    p, recs = track_capture(shared_capture("WM1-wand.pcap.gz"), TrackOptions())
    by = {}
    for r in recs:
        by.setdefault(r.device, []).append(r)
    assert set(by) == {"HMD", "T20", "WM1"}, set(by)
    for dev, rs in by.items():
        with_pose = sum(r.status in POSE_STATUSES for r in rs) / len(rs)
        ok = sum(r.status == "ok" for r in rs) / len(rs)
        assert with_pose >= 0.95 and ok >= 0.95, (dev, with_pose, ok)  # measured ok 0.97-1.00


@pytest.mark.parametrize("name, seconds", [("lh2_test_cal.pcap.gz", 6.0), ("lh1_test_cal.rec.gz", 4.0)])
def test_stationary_jitter_no_worse_than_the_sweep_estimator(name, seconds):
    out = {}
    for est in ("sweep", "fusion"):
        p, recs = track_capture(shared_capture(name), TrackOptions(estimator=est, max_seconds=seconds))
        for dev in sorted({r.device for r in recs}):
            P = np.array([r.T_world_device.t for r in recs if r.device == dev and r.ok])
            if len(P) > 50:
                P = P[len(P) // 4:]  # the settled part
                out.setdefault(dev, {})[est] = float(np.sqrt(np.mean(np.sum(np.diff(P, axis=0) ** 2, axis=1))))
    assert out
    for dev, j in out.items():
        assert set(j) == {"sweep", "fusion"}, (dev, j)
        assert j["fusion"] <= j["sweep"], (dev, j)  # measured lh1_test_cal HMD 8.7 vs 12.8 um
