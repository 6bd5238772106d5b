"""The per-hit classifier: against the simulator's per-hit truth (the committed reflection scene
and the fence scene), and on hand-made sweeps for each rule."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from simhelp import load_truth, trajectory_errors

from survive_py.simulate.engine import simulate
from survive_py.simulate.faults import FLAG_REFLECTION, FLAG_SPURIOUS
from survive_py.simulate.scene import load_scene
from survive_py.simulate.truth import read_json, truth_paths
from survive_py.tracking.hit_classifier import (
    FLAG_INVALID,
    FLAG_OK,
    FLAG_OUTLIER,
    REASON_DUPLICATE,
    REASON_NEIGHBOURS,
    REASON_REGION,
    ClassifierOptions,
    HitClassifier,
)
from survive_py.tracking.hit_classifier import FLAG_REFLECTION as F_REFL
from survive_py.tracking.tracker_pipeline import (
    TrackerPipeline,
    TrackOptions,
    track_capture,
)

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "captures" / "scenes"
FENCE = Path(__file__).parent / "scenes" / "lh2-fence.toml"
TRACKER_POINTS = np.array([[0.04, 0, 0], [-0.04, 0, 0], [0, 0.04, 0], [0, -0.04, 0], [0.03, 0.03, 0.01],
                           [-0.03, 0.03, 0.01], [0.03, -0.03, 0.01], [-0.03, -0.03, 0.01]])


def truth_flags(capture: Path, log_cols: dict) -> np.ndarray:
    """The simulator's truth flags of each logged hit (matched by sensor and tick; -1: no truth)."""
    doc = read_json(truth_paths(capture)[1])
    H = {k: np.asarray(v) for k, v in doc["hits"].items() if k in ("kind", "sensor", "tick", "flags")}
    sw = H["kind"] == 0
    key = H["tick"][sw].astype(np.int64) * 64 + H["sensor"][sw].astype(np.int64)
    order = np.argsort(key)
    key, fl = key[order], H["flags"][sw][order].astype(np.int64)
    q = log_cols["timecode"] * 64 + log_cols["sensor"]
    i = np.clip(np.searchsorted(key, q), 0, len(key) - 1)
    return np.where(key[i] == q, fl[i], -1)


def rates(capture: Path, pipe) -> dict:
    (dev,) = pipe.hit_log.devices
    c = pipe.hit_log.device_columns(dev)
    tf = truth_flags(capture, c)
    assert np.all(tf >= 0), "every decoded hit has a truth row"
    flagged = c["flag"] != FLAG_OK
    true = tf == 0
    refl = (tf & FLAG_REFLECTION) > 0
    spur = (tf & FLAG_SPURIOUS) > 0
    return {"reflected": refl.sum(), "reflected_flagged": flagged[refl].mean(), "true": true.sum(),
            "true_flagged": flagged[true].mean(), "spurious_flagged": flagged[spur].mean() if spur.any() else None}


@pytest.fixture(scope="module")
def fence(tmp_path_factory):
    """The fence scene and the same run without the panel: (capture, pipeline, records) each."""
    d = tmp_path_factory.mktemp("fence")
    sc = load_scene(FENCE)
    out = {}
    for name, scene in (("fence", sc), ("clear", replace(sc, faults=tuple(f for f in sc.faults if f.kind != "reflection")))):
        path = d / f"{name}.pcap.gz"
        simulate(scene, path)
        pipe, recs = track_capture(path, TrackOptions(log_hits=True))
        out[name] = (path, pipe, recs)
    return out


def test_reflection_scene_against_truth():
    """captures/scenes/lh2-reflections: two mirrors and spurious hits on a tracker at rest."""
    path = SCENES / "lh2-reflections.pcap.gz"
    pipe, cap = TrackerPipeline.from_capture(path, TrackOptions(log_hits=True))
    list(pipe.run_capture(cap))
    r = rates(path, pipe)
    assert r["reflected"] > 1000
    assert r["reflected_flagged"] >= 0.99
    assert r["true_flagged"] <= 0.01
    assert r["spurious_flagged"] >= 0.8


def test_fence_scene_against_truth(fence):
    path, pipe, _ = fence["fence"]
    r = rates(path, pipe)
    assert r["reflected"] > 0.2 * (r["reflected"] + r["true"])  # the panel adds over 20 % reflected hits
    assert r["reflected_flagged"] >= 0.99
    assert r["true_flagged"] <= 0.01


def test_fence_trajectory_error_within_1p1_of_the_clear_run(fence):
    """With the panel's reflections classified away, the run is as accurate as the clear one: within
    10 %, or within 20 um where both are at the noise (the two runs see the same IMU samples and
    true hits; at ~0.04 mm RMS, small changes elsewhere move either by +-20 %: measured 0.034-0.055
    mm for the clear run and 0.037-0.043 mm for the fence run across the levelling options and the
    lever-arm window).  Unfiltered, the same run is off by centimetres (below)."""
    err = {}
    for name, (path, _, recs) in fence.items():
        e = trajectory_errors([r for r in recs if r.ok], load_truth(path))
        err[name] = e.pos_rms_m
        assert sum(r.ok for r in recs) > 0.95 * len(recs)
    assert err["clear"] < 0.5e-3
    assert err["fence"] <= max(1.1 * err["clear"], err["clear"] + 20e-6), err


def test_unfiltered_fence_run_is_much_worse(fence):
    """The same classification with every hit passed on: the reflections wreck the station solve."""
    path = fence["fence"][0]
    pipe, recs = track_capture(path, TrackOptions(filter_hits=False, max_seconds=6.0, log_hits=True))
    ok = [r for r in recs if r.ok]
    bad = len(ok) < 0.5 * len(recs) or trajectory_errors(ok, load_truth(path)).pos_rms_m > 10e-3
    assert bad
    assert pipe.hit_log.count_flagged() > 0  # still classified and logged


def test_solver_sees_only_ok_hits(fence):
    """Every hit the estimator was given is an ok hit of the log."""
    path = fence["fence"][0]
    pipe, cap = TrackerPipeline.from_capture(path, TrackOptions(max_seconds=4.0, log_hits=True))
    pipe.survey(path)
    seen = []
    pipe.hit_filter_apply = pipe.hit_filter.apply

    def spy(device, sweeps, windows):
        sw, ws = pipe.hit_filter_apply(device, sweeps, windows)
        for s in sw:
            seen.append(np.asarray(s.timecodes, np.int64) * 64 + np.asarray(s.sensors, np.int64))
        for w in ws:
            seen.append(w.hit_timecode * 64 + w.meas.sensor)
        return sw, ws

    pipe.hit_filter.apply = spy
    list(pipe.run_capture(cap))
    (dev,) = pipe.hit_log.devices
    c = pipe.hit_log.device_columns(dev)
    keys = c["timecode"] * 64 + c["sensor"]
    ok_keys = keys[c["flag"] == FLAG_OK]
    bad_keys = keys[c["flag"] != FLAG_OK]
    given = np.concatenate(seen)
    assert len(bad_keys) > 100
    assert np.isin(given, ok_keys).all()
    assert not np.isin(given, bad_keys).any()


# ---- hand-made sweeps ---------------------------------------------------------------------------

def _sweeps(blocks):
    """blocks: list of (lighthouse, axis, t0_ticks, [(sensor, angle), ...]) -> classify() arrays."""
    lh, ax, se, an, tc, starts, ends = [], [], [], [], [], [], []
    for L, A, t0, hits in blocks:
        starts.append(len(an))
        for i, (s, a) in enumerate(hits):
            lh.append(L)
            ax.append(A)
            se.append(s)
            an.append(a)
            tc.append(t0 + 100 * i)
        ends.append(len(an))
    return [np.asarray(x) for x in (lh, ax, se, an, tc, starts, ends)]


def _direct(L, A, t0, shift=0.0):
    return (L, A, t0, [(s, 0.05 * A + 0.02 * (s % 4) - 0.01 * (s // 4) + shift) for s in range(8)])


def test_prediction_duplicate_and_outlier():
    clf = HitClassifier(TRACKER_POINTS)
    flag, *_ = clf.classify(*_sweeps([_direct(0, 0, 1_000_000), _direct(0, 1, 1_400_000)]))
    assert np.all(flag == FLAG_OK)
    # next turn: moved by 5 mrad; sensor 3 also seen 0.4 rad away (a reflection), sensor 5 15 mrad off
    L, A, t0, hits = _direct(0, 0, 2_000_000, shift=0.005)
    hits = [(s, a + (0.015 if s == 5 else 0.0)) for s, a in hits] + [(3, hits[3][1] + 0.4)]
    flag, _reason, resid, _ = clf.classify(*_sweeps([(L, A, t0, hits)]))
    assert flag[-1] == F_REFL
    assert flag[5] == FLAG_OUTLIER and abs(resid[5] - 0.015) < 2e-3
    assert np.all(flag[[0, 1, 2, 3, 4, 6, 7]] == FLAG_OK)
    assert np.all(np.abs(resid[[0, 1, 2, 3, 4, 6, 7]]) < 1e-6)  # the common 5 mrad is motion, not residual


def test_duplicate_without_prediction_keeps_the_hit_among_its_neighbours():
    clf = HitClassifier(TRACKER_POINTS, ClassifierOptions(extent_rad=0.5))
    L, A, t0, hits = _direct(1, 0, 1_000_000)
    hits = hits + [(2, hits[2][1] + 0.3)]  # inside the wide reach, but farther from the neighbours
    flag, reason, *_ = clf.classify(*_sweeps([(L, A, t0, hits)]))
    assert flag[2] == FLAG_OK and flag[-1] == F_REFL and reason[-1] == REASON_DUPLICATE


def test_neighbours_and_invalid():
    clf = HitClassifier(TRACKER_POINTS)
    L, A, t0, hits = _direct(0, 0, 1_000_000)
    hits = hits + [(6, 0.6), (4, float("nan")), (30, 0.0)]  # far away; NaN; beyond the 8-sensor model
    flag, reason, *_ = clf.classify(*_sweeps([(L, A, t0, hits)]))
    assert flag[8] == F_REFL and reason[8] == REASON_NEIGHBOURS
    assert flag[9] == FLAG_INVALID and flag[10] == FLAG_INVALID
    assert np.all(flag[:8] == FLAG_OK)


def test_learned_region_flags_a_reflection_seen_alone():
    """Reflections seen beside direct hits teach the map; later, with the direct path blocked and no
    fresh prediction, the reflection alone lands in the learned cells and is flagged there."""
    clf = HitClassifier(TRACKER_POINTS, ClassifierOptions(region_min_hits=10))
    t = 1_000_000
    blocks = []
    for k in range(20):
        for A in (0, 1):
            L_, A_, t0, hits = _direct(0, A, t + k * 1_000_000 + A * 400_000)
            refl = [(s, 0.7 + 0.01 * s + 0.02 * A) for s in range(4)]
            blocks.append((L_, A_, t0, hits + refl))
    flag, _reason, *_ = clf.classify(*_sweeps(blocks))
    assert np.count_nonzero(flag == F_REFL) == 20 * 2 * 4
    # 1 s later (predictions stale): only the reflection, both axes
    t1 = t + 21 * 1_000_000 + 48_000_000
    flag2, reason2, *_ = clf.classify(*_sweeps([(0, A, t1 + A * 400_000, [(s, 0.7 + 0.01 * s + 0.02 * A)
                                                                          for s in range(4)]) for A in (0, 1)]))
    assert np.all(flag2[4:] == F_REFL) and np.all(reason2[4:] == REASON_REGION)


def test_fence_map_shows_the_panel(fence, tmp_path):
    """The map of station 0 has a reflective region where the truth's reflected hits are; station 5,
    which the panel does not reflect, has none."""
    from survive_py.tracking.health_report import station_maps
    from survive_py.tracking.reflection_plot import plot_station_map

    path, pipe, _ = fence["fence"]
    maps = station_maps(pipe.hit_log)
    doc = read_json(truth_paths(path)[1])
    H = {k: np.asarray(v) for k, v in doc["hits"].items() if k in ("kind", "station", "axis", "flags", "angle_model_rad")}
    refl = (H["kind"] == 0) & ((H["flags"].astype(int) & FLAG_REFLECTION) > 0)
    assert set(H["station"][refl].tolist()) == {0}
    regs = maps[0].regions
    assert regs and regs[0]["flagged_hits"] > 0.5 * maps[0].flagged_hits
    cells = maps[0].reflective
    from survive_py.tracking.reflection_map import cell_index

    # most of the truth's reflected hits fall into the learned reflective cells (axis-0/axis-1 medians
    # of each turn's reflected hits per sensor)
    a0 = H["angle_model_rad"][refl & (H["axis"] == 0)].astype(float)
    a1 = H["angle_model_rad"][refl & (H["axis"] == 1)].astype(float)
    box0, box1 = regs[0]["axis0_rad"], regs[0]["axis1_rad"]
    assert ((a0 >= box0[0]) & (a0 <= box0[1])).mean() > 0.6
    assert ((a1 >= box1[0]) & (a1 <= box1[1])).mean() > 0.6
    assert cells[cell_index([np.median(a0)])[0], cell_index([np.median(a1)])[0]]
    assert maps[5].regions == [] and maps[5].flagged_hits == 0
    png = plot_station_map(maps[0], tmp_path / "lh0.png")
    assert png.stat().st_size > 20_000


def test_fence_sweep_estimator_within_1p1_of_the_clear_run(fence):
    """The per-sweep estimator too sees only ok hits (its windows are filtered by the same hook)."""
    err = {}
    for name, (path, _, _) in fence.items():
        _, recs = track_capture(path, TrackOptions(estimator="sweep"))
        assert sum(r.ok for r in recs) > 0.95 * len(recs)
        err[name] = trajectory_errors([r for r in recs if r.ok], load_truth(path)).pos_rms_m
    assert err["fence"] <= 1.1 * err["clear"]


def test_live_path_classifies_as_the_replay_path():
    """One event at a time (TrackerPipeline.push, one sweep per block) gives every hit the flag the
    columnar replay gives it."""
    path = SCENES / "lh2-reflections.pcap.gz"
    logs = []
    for live in (False, True):
        pipe, cap = TrackerPipeline.from_capture(path, TrackOptions(max_seconds=2.0, log_hits=True))
        list(pipe.run(cap.events()) if live else pipe.run_capture(cap))
        c = pipe.hit_log.device_columns("T20")
        o = np.lexsort((c["sensor"], c["timecode"]))
        logs.append({k: v[o] for k, v in c.items()})
    a, b = logs
    n = min(len(a["timecode"]), len(b["timecode"]))
    assert n > 2000 and abs(len(a["timecode"]) - len(b["timecode"])) < 40  # the stop at 2 s may cut a sweep
    np.testing.assert_array_equal(a["timecode"][:n - 40], b["timecode"][:n - 40])
    assert np.mean(a["flag"][:n - 40] == b["flag"][:n - 40]) == 1.0
