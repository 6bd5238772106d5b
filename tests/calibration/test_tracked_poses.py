"""Tracked poses as arrays: one device, time order, failed records kept without a pose, excluded hits."""

from __future__ import annotations

import numpy as np

from calibration.capture_clock import fit_host_clock
from calibration.tracked_poses import excluded_hits, poses_from_records
from solver.se3 import Transform, so3_exp
from survive_py.tracking.pose_record import PoseRecord


def _rec(tc: int, dev: str = "T20", used: int = 30, total: int = 30, ok: bool = True) -> PoseRecord:
    if not ok:
        return PoseRecord.failed(dev, tc, "lost", measurements=total)
    T = Transform(so3_exp([0.0, 0.0, tc * 1e-9]), np.array([tc * 1e-9, 0.0, 1.0]))
    return PoseRecord(dev, tc, "ok", True, T, np.eye(6) * 1e-8, None, 1e-4, used, total,
                      velocity_world=np.zeros(3), angular_velocity_body=np.zeros(3), estimator="fusion")


def test_excluded_hits_counts_what_the_tracking_left_out() -> None:
    assert excluded_hits(_rec(0, used=27, total=30)) == 3
    assert excluded_hits(_rec(0, used=30, total=30)) == 0
    # a sweep pose averaged over a still run counts the run's angles as used: never negative
    assert excluded_hits(_rec(0, used=300, total=30)) == 0


def test_records_to_arrays_on_the_host_clock() -> None:
    recs = [_rec(96_000_000, used=28), _rec(48_000_000), _rec(72_000_000, ok=False), _rec(60_000_000, dev="WM0")]
    clock = fit_host_clock("T20", np.array([48_000_000, 96_000_000]), np.array([10.0, 11.0]))
    tp = poses_from_records(recs, "T20", clock)
    assert list(tp.timecode) == [48_000_000, 72_000_000, 96_000_000]
    assert np.allclose(tp.host_s, [10.0, 10.5, 11.0])
    assert list(tp.ok) == [True, False, True] and np.isnan(tp.p[1]).all()
    assert list(tp.excluded) == [0, 30, 2] and list(tp.measurements) == [30, 30, 30]  # a failed solve used none
    assert np.allclose(tp.p[2], [0.096, 0.0, 1.0]) and np.allclose(tp.covariance[0], np.eye(6) * 1e-8)


def test_flagged_hits_come_from_the_hit_log_of_the_run() -> None:
    """Hits flagged before the solve never reach a record: a stop counts them from the hit log, over
    the span of its records (ticks, inclusive), for its own device only."""
    import dataclasses

    from survive_py.tracking.hit_classifier import FLAG_NAMES
    from survive_py.tracking.hit_log import HitLog

    log = HitLog()
    tc = np.array([40_000_000, 50_000_000, 60_000_000, 70_000_000, 97_000_000], np.int64)
    flag = np.array([FLAG_NAMES.index(f) for f in ("reflection", "ok", "outlier", "reflection", "outlier")])
    z = np.zeros(len(tc), np.int64)
    log.append("T20", timecode=tc, lighthouse=z, sensor=z, axis=z, angle=np.zeros(len(tc)), flag=flag,
               reason=z, residual=np.zeros(len(tc)), other_angle=np.full(len(tc), np.nan))
    log.append("WM0", timecode=tc, lighthouse=z, sensor=z, axis=z, angle=np.zeros(len(tc)), flag=flag,
               reason=z, residual=np.zeros(len(tc)), other_angle=np.full(len(tc), np.nan))
    recs = [_rec(48_000_000), _rec(72_000_000), _rec(96_000_000)]
    tp = poses_from_records(recs, "T20", None)
    assert tp.flagged_hits(np.arange(3)) == 0  # no log kept
    tp = dataclasses.replace(tp, hit_log=log)
    assert tp.flagged_hits(np.arange(3)) == 2  # 60 and 70 M ticks; 40 M and 97 M are outside 48-96 M
    assert tp.flagged_hits(np.array([0])) == 0 and tp.flagged_hits(np.array([], np.int64)) == 0
