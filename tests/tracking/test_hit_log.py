"""The hit log: counts over a time span, the CSV, and per-sample window counts."""

from __future__ import annotations

import numpy as np

from survive_py.tracking.hit_classifier import FLAG_OK, FLAG_OUTLIER, FLAG_REFLECTION
from survive_py.tracking.hit_log import (
    HIT_COLUMNS,
    HitLog,
    read_hits_csv,
    window_counts,
)


def _log() -> HitLog:
    log = HitLog()
    tc = np.arange(10, dtype=np.int64) * 1000
    flag = np.array([0, 1, 0, 2, 0, 0, 1, 0, 0, 0], np.int8)
    log.append("T20", timecode=tc, lighthouse=np.zeros(10), sensor=np.arange(10), axis=np.zeros(10),
               angle=np.linspace(-0.1, 0.1, 10), flag=flag, reason=np.where(flag > 0, 1, 0),
               residual=np.where(flag == 2, 0.02, np.nan), other_angle=np.full(10, 0.05))
    log.append("WM0", timecode=np.array([500]), lighthouse=[1], sensor=[3], axis=[1], angle=[0.2], flag=[FLAG_REFLECTION],
               reason=[2], residual=[np.nan], other_angle=[np.nan])
    return log


def test_counts_in_a_time_span():
    log = _log()
    assert log.counts("T20") == {"ok": 7, "reflection": 2, "outlier": 1, "invalid": 0}
    assert log.count_flagged("T20", 0, 3000) == 2  # hits 1 (reflection) and 3 (outlier), ends included
    assert log.count_flagged("T20", 3001, 5999) == 0
    assert log.count_flagged(None, 0, 1000) == 2  # both devices
    assert log.count_flagged("T20", 6000, None) == 1
    assert len(log) == 11


def test_csv_round_trip(tmp_path):
    log = _log()
    p = tmp_path / "hits.csv"
    assert log.write_csv(p) == 11
    header = p.read_text().splitlines()[0].split(",")
    assert header[:7] == ["timecode", "device", "lighthouse", "sensor", "axis", "angle", "flag"]
    assert tuple(header) == HIT_COLUMNS
    H = read_hits_csv(p)
    t20 = H["device"] == "T20"
    assert H["timecode"][t20].tolist() == list(range(0, 10000, 1000))
    assert H["flag"][t20].tolist()[:4] == ["ok", "reflection", "ok", "outlier"]
    assert H["reason"][t20][1] == "prediction"
    np.testing.assert_allclose(H["angle"][t20], np.linspace(-0.1, 0.1, 10), atol=1e-9)
    assert np.isnan(H["residual"][t20][0]) and H["residual"][t20][3] == 0.02


def test_window_counts():
    hit_tc = np.arange(0, 100, 10)  # hits at 0, 10, ..., 90
    flagged = hit_tc % 30 == 0  # 0, 30, 60, 90
    samples = np.array([50, 20, 95])  # any order
    n, f = window_counts(hit_tc, flagged, samples, max_window_ticks=1000)
    # windows: 20 -> (-inf, 20] (0, 10, 20); 50 -> (20, 50]: 30, 40, 50; 95 -> (50, 95]: 60..90
    assert n.tolist() == [3, 3, 4]
    assert f.tolist() == [1, 1, 2]
    n, f = window_counts(hit_tc, flagged, samples, max_window_ticks=15)
    assert n.tolist() == [2, 2, 1]  # (35, 50]; (5, 20]; (80, 95]


def test_flags_are_named():
    assert (FLAG_OK, FLAG_REFLECTION, FLAG_OUTLIER) == (0, 1, 2)


def test_small_blocks_merge_to_the_same_columns():
    rng = np.random.default_rng(3)
    n = 2000
    cols = dict(timecode=np.arange(n, dtype=np.int64), lighthouse=rng.integers(0, 16, n), sensor=rng.integers(0, 32, n),
                axis=rng.integers(0, 2, n), angle=rng.normal(0, 0.5, n), flag=rng.integers(0, 4, n),
                reason=rng.integers(0, 8, n), residual=rng.normal(0, 1e-3, n), other_angle=rng.normal(0, 0.5, n))
    big, small = HitLog(), HitLog()
    big.append("A", **cols)
    i = 0
    while i < n:  # one sweep at a time, as the live path appends
        j = min(n, i + int(rng.integers(1, 12)))
        small.append("A", **{k: v[i:j] for k, v in cols.items()})
        i = j
    assert len(small) == n
    a, b = big.device_columns("A"), small.device_columns("A")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    np.testing.assert_array_equal(a["angle"], cols["angle"])  # angles kept exactly
    assert np.max(np.abs(a["residual"] - cols["residual"])) < 1e-9
    assert small.count_flagged("A", 100, 199) == int(np.count_nonzero(cols["flag"][100:200]))
