"""The columnar light path (``LightDecoder.push_columns``) on every recording of the light tests:
libsurvive's A / B lines as the oracle (as for ``push``), exactly the outputs of ``push`` whatever
the chunk sizes, the same OOTX calibrations, counters and station summaries; and the API's edges
(empty and mixed batches, batches of several pieces, interleaving with ``push``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decoder.columns import EventColumns, in_order
from decoder.events import Lh2Sweep, Lh2Sync, LightPulse, OotxEvent, SweepAngle
from decoder.light import ANGLE_DTYPES, LightDecoder

# (recording, lh1_legacy, required share of the oracle's angles matched, max share of extras,
#  max number of extras): the thresholds of test_light_lh1 / test_light_lh2
CASES = [
    ("oracle/wireless-tracker.libsurvive.rec.gz", False, 0.999, 0.001, None),
    ("oracle/vive_cal.libsurvive.rec.gz", False, 0.999, 0.001, None),
    ("lh1_test_cal.rec.gz", True, 0.999, 0.01, None),
    ("lh1_test_cal.rec.gz", False, 0.98, 0.01, None),
    ("oracle/lh2_test_cal.libsurvive.rec.gz", False, 0.999, None, 0),
    ("oracle/tracker-gen2-wired-buttons.libsurvive.rec.gz", False, 0.999, None, 0),
    ("tracker-cal-attempt.rec.gz", False, 0.999, None, 0),
    ("haagh-tracking.rec.gz", False, 0.999, None, 0),
    ("lh2_test_cal.rec.gz", False, 0.999, None, 1),
]
IDS = [f"{c[0].split('/')[-1]}{'-legacy' if c[1] else ''}" for c in CASES]
CHUNKINGS = ["whole", "ones", "random"]


def _same_outputs(a: list, b: list) -> None:
    """Two output sequences are the same events in the same order (angles to 1e-12 rad)."""
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert type(x) is type(y)
        if type(x) is SweepAngle:
            assert x[:6] == y[:6] and x.length == y.length, (x, y)
            assert abs(x.angle - y.angle) <= 1e-12, (x, y)
        else:
            assert x == y


@pytest.mark.parametrize("rec,legacy,need,extra_share,extra_n", CASES, ids=IDS)
def test_columns_match_libsurvive(light_tools, rec, legacy, need, extra_share, extra_n):
    d = light_tools.decode_columns(rec, lh1_legacy=legacy)
    assert len(d.oracle) > 1000
    assert d.matched_share() >= need
    extra = d.extra()
    if extra_share is not None:
        assert len(extra) <= extra_share * len(d.ours)
    if extra_n is not None:
        assert len(extra) <= extra_n
    worst = max(abs(d.ours[k] - a) for k, a in d.oracle.items() if k in d.ours)
    assert worst < light_tools.ANGLE_TOLERANCE_RAD
    if d.ours and next(iter(d.ours))[1] == 1:
        assert all(-math.pi / 2 <= a <= math.pi / 2 for a in d.ours.values())


@pytest.mark.parametrize("chunking", CHUNKINGS)
@pytest.mark.parametrize("rec,legacy", [c[:2] for c in CASES], ids=IDS)
def test_columns_equal_push_in_any_chunks(light_tools, rec, legacy, chunking):
    ref = light_tools.decode(rec, lh1_legacy=legacy)
    got = light_tools.decode_columns(rec, lh1_legacy=legacy, chunking=chunking)
    assert set(got.outputs) == set(ref.outputs)
    for dev in ref.outputs:
        _same_outputs(got.outputs[dev], ref.outputs[dev])
    assert sorted(map(tuple, got.ootx), key=repr) == sorted(map(tuple, ref.ootx), key=repr)
    for dev, dec in ref.decoders.items():
        assert got.decoders[dev].counters == dec.counters
        assert got.decoders[dev].stations == dec.stations
        assert got.decoders[dev].gen == dec.gen and got.decoders[dev].locked == dec.locked


@pytest.mark.parametrize("rec", ["tracker-cal-attempt.rec.gz", "haagh-tracking.rec.gz"])
def test_lh2_sweeps_before_syncs_in_the_call_change_nothing(light_tools, rec):
    ref = light_tools.decode(rec)
    got = light_tools.decode_columns(rec, chunking="random", reverse=True)
    assert ref.outputs and set(got.outputs) == set(ref.outputs)
    assert sum(len(v) for v in ref.outputs.values()) > 10000
    for dev in ref.outputs:
        _same_outputs(got.outputs[dev], ref.outputs[dev])


def test_batches_in_pieces_and_any_argument_order(light_tools):
    """Several batches of one kind in one call (in any argument order) are merged by ``order``."""
    rec = light_tools.read_recording(light_tools.path("oracle/lh2_test_cal.libsurvive.rec.gz"))
    ref = light_tools.decode("oracle/lh2_test_cal.libsurvive.rec.gz")
    rng = np.random.default_rng(3)
    for dev, d in rec.devices.items():
        pieces = []
        for c in d.columns().values():
            cuts = np.sort(rng.choice(np.arange(1, len(c)), size=min(4, len(c) - 1), replace=False))
            for a, b in zip([0, *cuts], [*cuts, len(c)]):
                pieces.append(EventColumns(c.kind, dev, c.order[a:b], {f: v[a:b] for f, v in c.cols.items()}))
        rng.shuffle(pieces)
        dec = LightDecoder(dev, d.sensor_count)
        _same_outputs(in_order(dec.push_columns(*pieces)), ref.outputs[dev])


def test_push_and_push_columns_share_the_state(light_tools):
    """Alternating single events and column chunks on one decoder gives the outputs of ``push``."""
    for name in ("oracle/vive_cal.libsurvive.rec.gz", "tracker-cal-attempt.rec.gz"):
        rec = light_tools.read_recording(light_tools.path(name))
        ref = light_tools.decode(name)
        for dev, d in rec.devices.items():
            dec = LightDecoder(dev, d.sensor_count)
            seq: list = []
            for k, (a, b) in enumerate(light_tools.chunk_bounds(len(d.events), "random")):
                if k % 2:
                    for ev in d.events[a:b]:
                        seq.extend(dec.push(ev))
                else:
                    seq.extend(in_order(dec.push_columns(*light_tools.slice_columns(d, a, b))))
            _same_outputs(seq, ref.outputs[dev])
            assert dec.counters == ref.decoders[dev].counters


def test_output_columns_form(light_tools):
    rec = light_tools.read_recording(light_tools.path("oracle/wireless-tracker.libsurvive.rec.gz"))
    dev, d = next(iter(rec.devices.items()))
    res = LightDecoder(dev, d.sensor_count).push_columns(*d.columns().values())
    ang = res[0]
    assert ang.kind == "angle" and ang.device == dev and len(ang) > 1000
    assert {f: a.dtype for f, a in ang.cols.items()} == {f: np.dtype(t) for f, t in ANGLE_DTYPES.items()}
    assert ang.order.dtype == np.int64 and (np.diff(ang.order) >= 0).all()
    assert set(SweepAngle._fields) - {"device"} == set(ang.cols)
    assert (ang.cols["gen"] == 1).all() and (ang.cols["length"] > 0).all()
    # each angle's order is that of a pulse of this device, at or after the hit itself
    assert np.isin(ang.order, d.columns()["pulse"].order).all()
    ootx = [r for r in res[1:]]
    assert len(ootx) == 1 and ootx[0].kind == "ootx" and len(ootx[0]) >= 1
    ev = next(ootx[0].events())
    assert isinstance(ev, OotxEvent) and ev.gen == 1 and ev.device == dev and ev.calibration.id


def test_empty_bad_and_foreign_batches():
    dec = LightDecoder("X", 8)
    res = dec.push_columns()
    assert len(res) == 1 and res[0].kind == "angle" and len(res[0]) == 0
    assert set(res[0].cols) == set(ANGLE_DTYPES) and dec.lh1 is None and dec.lh2 is None
    empty = EventColumns("pulse", "X", np.zeros(0, np.int64),
                         {"timecode": np.zeros(0, np.int64), "sensor": np.zeros(0, np.int16),
                          "hw_sensor": np.zeros(0, np.int16), "length": np.zeros(0, np.int32)})
    assert len(dec.push_columns(empty)[0]) == 0 and dec.gen is None
    with pytest.raises(ValueError):
        dec.push_columns(EventColumns("pulse", "Y", empty.order, empty.cols))
    with pytest.raises(ValueError):
        dec.push_columns(EventColumns("imu", "X", empty.order, {}))
    # out-of-range sensors and channels are counted as push counts them
    n = 50
    tc = np.arange(n, dtype=np.int64) * 1000
    sensor = np.where(np.arange(n) % 3 == 0, 40, np.arange(n) % 8).astype(np.int16)
    sensor[5] = -3
    ch = np.where(np.arange(n) % 5 == 0, 17, 4).astype(np.int16)
    order = np.arange(n, dtype=np.int64)
    ones = np.ones(n, np.int8)
    cols = [EventColumns("pulse", "X", order, {"timecode": tc, "sensor": sensor, "hw_sensor": sensor,
                                                "length": np.full(n, 3000, np.int32)}),
            EventColumns("sync", "X", order, {"timecode": tc, "channel": ch, "ootx": ones, "gen": ones}),
            EventColumns("sweep", "X", order, {"timecode": tc + 500, "channel": ch, "sensor": sensor,
                                                "hw_sensor": sensor, "half_clock": ones})]
    a = LightDecoder("X", 8)
    a.push_columns(*cols)
    b = LightDecoder("X", 8)
    evs = []
    for c in cols:
        evs.extend(zip(c.order.tolist(), c.events()))
    for _, ev in sorted(evs, key=lambda x: (x[0], type(x[1]) is Lh2Sweep)):  # a sync first on equal order
        b.push(ev)
    assert a.counters == b.counters
    # 17 of sensor 40, one of -3; a sweep's sensor is checked before its channel (17: 10 syncs and
    # the 5 sweeps of a good sensor)
    assert a.counters["lh1_bad_sensor"] == 18 and a.counters["lh2_bad_channel"] == 15
    assert a.counters["rejected_events"] == 18


def test_one_event_columns_match_push_exactly():
    """The live path and the capture path are one kernel: a single event as a batch of one."""
    rng = np.random.default_rng(11)
    a, b = LightDecoder("X", 4), LightDecoder("X", 4)
    t = 10_000_000
    for i in range(3000):
        t += int(rng.integers(1, 30_000))
        if i % 3:
            ev = Lh2Sweep("X", t, 2, int(rng.integers(0, 4)), 0, int(rng.integers(0, 2)))
            c = EventColumns("sweep", "X", np.array([i]), {"timecode": np.array([t]), "channel": np.array([2]),
                                                          "sensor": np.array([ev.sensor]), "hw_sensor": np.array([0]),
                                                          "half_clock": np.array([ev.half_clock])})
        else:
            ev = Lh2Sync("X", t, 2, i & 1, 1)
            c = EventColumns("sync", "X", np.array([i]), {"timecode": np.array([t]), "channel": np.array([2]),
                                                         "ootx": np.array([i & 1]), "gen": np.array([1])})
        r1 = a.push(ev)
        r2 = in_order(b.push_columns(c))
        _same_outputs(r2, list(r1))
    p = LightPulse("X", t, 1, 1, 3000)
    a.push(p)
    b.push_columns(EventColumns("pulse", "X", np.array([0]), {"timecode": np.array([t]), "sensor": np.array([1]),
                                                              "hw_sensor": np.array([1]), "length": np.array([3000])}))
    assert a.counters == b.counters
