"""Pose records (``survive_py.tracking.pose_record``): packed for a second process's way back and
unpacked, every field is what it was (poses, covariances, velocities present or None, the rest)."""

from __future__ import annotations

import pickle

import numpy as np

from solver.se3 import Transform
from survive_py.tracking.pose_record import PoseRecord, pack_records, unpack_records


def _records() -> list[PoseRecord]:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    full = PoseRecord("T20", 123_456_789_012, "ok", True, Transform.from_quat([0.9, 0.1, -0.3, 0.2], [0.1, -2, 3]),
                      A @ A.T, np.diag([1e-8, 2e-8, 3e-8]), 6.5e-5, 40, 42, {0: 12, 1: 10}, {0: 6e-5, 1: 7e-5},
                      {"gated": 2}, {3: "no calibration"}, "still", np.array([0.1, 0.2, -0.3]),
                      np.array([1.0, -2.0, 0.5]), "fusion")
    bare = PoseRecord.failed("WM1", 5, "lost", "no light for 0.5 s", estimator="fusion")
    no_cov = PoseRecord("T20", 7, "imu_only", True, Transform.identity(), velocity_world=np.zeros(3),
                        estimator="fusion")
    return [full, bare, no_cov]


def test_packed_records_come_back_equal():
    recs = _records()
    back = unpack_records(pickle.loads(pickle.dumps(pack_records(recs))))
    assert len(back) == len(recs)
    for a, b in zip(recs, back, strict=True):
        for name in PoseRecord.__dataclass_fields__:
            x, y = getattr(a, name), getattr(b, name)
            if name == "T_world_device":
                assert (x is None) == (y is None)
                if x is not None:
                    assert np.array_equal(x.R, y.R) and np.array_equal(x.t, y.t)
            elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
                assert x is not None and y is not None and np.array_equal(x, y), name
            elif isinstance(x, float) and np.isnan(x):
                assert np.isnan(y)
            else:
                assert x == y, (name, x, y)


def test_no_records_pack():
    assert unpack_records(pack_records([])) == []
