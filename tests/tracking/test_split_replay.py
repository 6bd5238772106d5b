"""A replay split over two processes (``survive_py.tracking.split_replay``).

The plan on made-up batch times: the second's stretch ``SECOND_LONGER_S`` longer, the split
``WARMUP_S`` after the second process's start and the first's stop the lag (and margin) after it,
each device on its own clock, the seam moved into a stop seen by every station; a short capture
is not split.  ``_cut`` keeps IMU and angle rows by timecode.  On the committed ``lh2-robot``
scene (20 s, split although shorter than ``MIN_CAPTURE_S``, by planning with a lower bound): the
records before the split are the sequential run's exactly, those after it within microns (median;
the same keyframes; the warm-up's fresh start is all that differs) and 0.1 mm at most (the stop
under the one-station occlusion that follows the seam), the ATE the sequential one's, the counters
theirs.  When the second process's warm-up does not settle, what
it learned (IMU noise, the IMU's relative error, the light's floor) is not what the first had
learned by the split, or it fails after it, the first goes on alone and the records are the
sequential ones (the last batch of the first's stretch is then fed in two parts:
exactly equal before the split, microns after).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from simhelp import load_truth, trajectory_errors

from decoder.columns import EventColumns
from decoder.timecode import TICKS_PER_SECOND
from survive_py.pipeline import open_capture
from survive_py.tracking import split_replay
from survive_py.tracking.split_replay import MARGIN_S, SECOND_LONGER_S, WARMUP_S, _cut, _unlike, plan_split
from survive_py.tracking.tracker_pipeline import TrackerPipeline, TrackOptions, track_capture

SCENE = Path(__file__).resolve().parents[2] / "captures" / "scenes" / "lh2-robot.pcap.gz"
LAG_S = 2.5
TPS = TICKS_PER_SECOND


def _starts(duration_s: float, batch_s: float, offsets: dict[str, int]) -> list[dict[str, int]]:
    n = int(duration_s / batch_s) + 1
    return [{d: off + int(i * batch_s * TPS) for d, off in offsets.items()} for i in range(n)]


def test_the_plan_gives_the_second_the_longer_stretch_split_after_the_warm_up_and_stopped_after_the_lag():
    offsets = {"T20": 5_000_000_000, "WM1": 123_456_789}
    starts = _starts(60.0, 4.0, offsets)
    plan = plan_split(starts, LAG_S)
    assert plan is not None
    for d in offsets:
        assert plan.split_tc[d] - plan.start_tc[d] == int(WARMUP_S * TPS)
        assert plan.stop_tc[d] - plan.split_tc[d] == int((LAG_S + MARGIN_S) * TPS)
    assert plan.split_tc["T20"] - plan.split_tc["WM1"] == offsets["T20"] - offsets["WM1"]  # each on its clock
    end = starts[-1]["T20"] + int(4.0 * TPS)  # the last batch's start plus a batch
    first = (plan.stop_tc["T20"] - starts[0]["T20"]) / TPS
    second = (end - plan.start_tc["T20"]) / TPS
    assert abs(second - first - SECOND_LONGER_S) < 1e-6, (first, second)
    for tc, b in ((plan.start_tc, plan.start_batch), (plan.stop_tc, plan.stop_batch)):
        assert starts[b]["T20"] <= tc["T20"] < starts[b + 1]["T20"]
    assert starts[plan.verdict_batch]["T20"] >= plan.split_tc["T20"] > starts[plan.verdict_batch - 1]["T20"]
    assert plan.tally_batch == plan.start_batch + 1 <= plan.stop_batch


def test_a_device_first_seen_in_the_second_stretch_is_fresh_there():
    starts = _starts(60.0, 4.0, {"T20": 0})
    plan0 = plan_split(starts, LAG_S)
    late = [dict(b, WM1=b["T20"] + 7) if i > plan0.start_batch else b for i, b in enumerate(starts)]
    early = [dict(b, WM1=b["T20"] + 7) for b in starts]
    assert plan_split(late, LAG_S).fresh == frozenset({"WM1"})  # its warm-up is not waited for
    assert plan_split(early, LAG_S).fresh == frozenset()


def test_the_seam_goes_into_the_nearest_stop_that_every_station_sees():
    starts = _starts(60.0, 4.0, {"T20": 0})
    free = plan_split(starts, LAG_S)
    t_split = free.split_tc["T20"]
    tps = int(TPS)
    stops = [(t_split - 9 * tps, t_split - 5 * tps, 2),  # full view, 5 s before
             (t_split + 2 * tps, t_split + 4 * tps, 1),  # nearer, but one station hidden
             (t_split + 6 * tps, t_split + 8 * tps, 2)]  # full view, 6 s after
    plan = plan_split(starts, LAG_S, stops=stops, stops_device="T20")
    assert plan.split_tc["T20"] == t_split - 5 * tps - int(0.5 * TPS)  # 0.5 s inside the nearest full-view stop
    far = [(t_split + 20 * tps, t_split + 25 * tps, 2)]  # beyond 15 % of the capture: left where it was
    assert plan_split(starts, LAG_S, stops=far, stops_device="T20").split_tc == free.split_tc


def test_a_short_capture_or_one_batch_is_not_split():
    assert plan_split(_starts(20.0, 4.0, {"T20": 0}), LAG_S) is None  # below MIN_CAPTURE_S
    assert plan_split(_starts(60.0, 61.0, {"T20": 0}), LAG_S) is None  # nothing to share
    assert plan_split([], LAG_S) is None


def test_cut_keeps_imu_and_angle_rows_by_timecode_and_the_rest_below():
    tc = np.array([10, 20, 30, 40], np.int64)
    imu = EventColumns("imu", "T20", np.arange(4, dtype=np.int64), {"timecode": tc, "accel_g": np.ones((4, 3))})
    ootx = EventColumns("ootx", "T20", np.arange(1, dtype=np.int64), {"timecode": tc[:1]})
    below = _cut([imu, ootx], {"T20": 25}, below=True)
    above = _cut([imu, ootx], {"T20": 25}, below=False)
    assert [c.kind for c in below] == ["imu", "ootx"] and [c.kind for c in above] == ["imu"]
    assert below[0].cols["timecode"].tolist() == [10, 20] and above[0].cols["timecode"].tolist() == [30, 40]
    assert above[0].cols["accel_g"].shape == (2, 3) and above[0].order.tolist() == [2, 3]
    other = _cut([imu], {"WM1": 25}, below=False)  # a device without a bound: not cut, only below
    assert other == [] and _cut([imu], {"WM1": 25}, below=True) == [imu]


@pytest.fixture(scope="module")
def sequential():
    return track_capture(SCENE, TrackOptions())


def _split(scene: Path = SCENE):
    """(pipeline, records, plan) of a two-process replay planned with a 10 s minimum."""
    pipe = TrackerPipeline(TrackOptions(), scene, None)
    pipe.survey(scene, None)
    res = pipe._survey
    assert split_replay.eligible(pipe, res) is None
    plan = split_replay.plan_for(pipe, res, min_s=10.0)
    assert plan is not None
    fo = pipe.options.fusion  # the first tracks until every keyframe before the split is written
    assert all(plan.stop_tc[d] - plan.split_tc[d] == int((fo.lag_s + fo.update_span_s() + MARGIN_S) * TPS)
               for d in plan.split_tc)
    pipe._survey = None
    recs = list(split_replay.run_split(pipe, open_capture(scene), plan))
    return pipe, recs, plan


def _compare(seq, split, plan, median: bool = False):
    """(keys only in one, max position difference before the split, after it) in metres; with
    ``median`` also the median after it."""
    a = {(r.device, r.timecode): r for r in seq}
    b = {(r.device, r.timecode): r for r in split}
    before, after = [0.0], [0.0]
    for k in set(a) & set(b):
        if a[k].ok and b[k].ok:
            dist = float(np.linalg.norm(a[k].T_world_device.t - b[k].T_world_device.t))
            (before if k[1] < plan.split_tc[k[0]] else after).append(dist)
        elif a[k].ok != b[k].ok:
            (before if k[1] < plan.split_tc[k[0]] else after).append(np.inf)
    out = len(set(a) ^ set(b)), max(before), max(after)
    return (*out, float(np.median(after[1:]))) if median else out


def test_two_processes_give_the_sequential_records_before_the_split_and_microns_after(sequential):
    p1, seq = sequential
    p2, split, plan = _split()
    assert p2.split_note.startswith("two processes"), p2.split_note
    differ, before, after, median = _compare(seq, split, plan, median=True)
    n_after = sum(r.timecode >= plan.split_tc[r.device] for r in split)
    print(f"\nsplit: {n_after} of {len(split)} records from the second process; differences before "
          f"{before * 1e6:.2f} um, after {after * 1e6:.2f} um (median {median * 1e6:.2f} um)")
    assert differ == 0 and n_after > len(split) // 4
    assert before == 0.0
    # after it: microns, but for the stop under the one-station occlusion that follows the seam (its
    # range along the visible station's view rests on the IMU's bias, whose two estimates differ
    # within their noise, ~1 mm/s^2): measured 52 um there, against that stop's own 0.17 mm error
    assert median < 5e-6 and after < 1e-4, (median, after)
    truth = load_truth(SCENE)
    e1, e2 = trajectory_errors(seq, truth), trajectory_errors(split, truth)
    assert e2.pos_rms_m <= 1.05 * e1.pos_rms_m + 2e-6, (e1.pos_rms_m, e2.pos_rms_m)
    assert e2.rot_rms_deg <= 1.05 * e1.rot_rms_deg + 1e-4, (e1.rot_rms_deg, e2.rot_rms_deg)
    s1, s2 = p1.devices["T20"].estimator.stats, p2.devices["T20"].estimator.stats
    assert abs(s1["keyframes"] - s2["keyframes"]) <= 3, (s1["keyframes"], s2["keyframes"])
    assert abs(s1["light_factors"] - s2["light_factors"]) <= 10, (s1["light_factors"], s2["light_factors"])
    h1, h2 = p1.hit_filter.counts()["ok"], p2.hit_filter.counts()["ok"]
    assert abs(h1 - h2) <= 1e-3 * h1, (h1, h2)
    t1, t2 = p1.devices["T20"].estimator.gravity_tilt_deg, p2.devices["T20"].estimator.gravity_tilt_deg
    assert abs(t1 - t2) < 1e-3, (t1, t2)
    assert sorted(p1.messages) == sorted(p2.messages), (p1.messages, p2.messages)


def test_a_warm_up_that_does_not_settle_leaves_the_sequential_run(sequential, monkeypatch):
    monkeypatch.setattr(split_replay, "SETTLE_S", 1e6)  # no warm-up is that long
    p2, split, plan = _split()
    assert p2.split_note.startswith("one process (the second process: T20 was not tracked"), p2.split_note
    differ, before, after = _compare(sequential[1], split, plan)
    assert differ == 0 and before == 0.0 and after < 25e-6, (differ, before, after)
    assert p2.devices["T20"].estimator.stats["keyframes"] == sequential[0].devices["T20"].estimator.stats["keyframes"]


def test_what_the_two_runs_learned_must_agree_at_the_split():
    a = {"noise": (3.0e-3, 2.0e-4), "kappa": 0.0, "floor": 6.5e-5}
    assert _unlike(a, dict(a, noise=(3.3e-3, 1.9e-4), floor=6.0e-5)) is None  # measured twice, a few % apart
    assert _unlike(a, dict(a, noise=None)) == "IMU noise"  # not yet measured in the second's warm-up
    assert _unlike(a, dict(a, noise=(5.0e-3, 2.0e-4))) == "IMU noise"
    assert _unlike(a, dict(a, kappa=0.005)) == "IMU relative error"  # a real IMU's scale error, learned in motion
    assert _unlike(a, dict(a, floor=None)) == "light residual floor"
    assert _unlike(None, a) is None  # a device only the second process tracks


def test_a_second_process_that_learned_otherwise_leaves_the_sequential_run(sequential, monkeypatch):
    monkeypatch.setattr(split_replay, "LEARNED_REL", -1.0)  # any difference at all
    p2, split, plan = _split()
    assert p2.split_note.startswith("one process (the second process learned another IMU noise of T20"), \
        p2.split_note
    differ, before, after = _compare(sequential[1], split, plan)
    assert differ == 0 and before == 0.0 and after < 25e-6, (differ, before, after)


def test_a_second_process_that_fails_after_its_warm_up_leaves_the_sequential_run(sequential, monkeypatch):
    def broken(records):
        raise RuntimeError("made to fail")

    monkeypatch.setattr(split_replay, "pack_records", broken)  # (the second process packs its records at the end)
    p2, split, plan = _split()
    assert p2.split_note.startswith("one process (the second failed"), p2.split_note
    assert "made to fail" in p2.split_note
    differ, before, after = _compare(sequential[1], split, plan)
    assert differ == 0 and before == 0.0 and after < 25e-6, (differ, before, after)
