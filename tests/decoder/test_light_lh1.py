"""LH1 light decoding: synthetic schedules with known answers, and libsurvive's A lines on real
captures (oracle: same device, lighthouse, sensor, axis and timecode, angle within 1e-5 rad)."""

from __future__ import annotations

import math
import random

import pytest

from decoder.events import LightPulse, OotxEvent, SweepAngle
from decoder.lh1_disambiguator import ANGLE_PER_TICK, Lh1Disambiguator, acode_of_length, acode_timing
from decoder.light import LightDecoder
from survive_py.simulate.ootx_encode import frame_bits

CYCLE = 1_600_000
# (window offset, station 1's acode, station 0's acode, sweeping station, axis) per 400k window
SCHEDULE = ((0, 4, 0, 0, 0), (400_000, 5, 1, 0, 1), (800_000, 0, 4, 1, 0), (1_200_000, 1, 5, 1, 1))


def v6(ident: int, mode: int) -> bytes:
    import struct
    h = lambda x: struct.pack("<e", x)  # noqa: E731
    p = struct.pack("<HI", (40 << 6) | 6, ident) + h(0.05) + h(0.06) + h(0.001) + h(-0.002)
    p += bytes([0, 9]) + h(-0.002) + h(0.003) + struct.pack("<bbb", 0, 127, 0)
    p += h(2.9) + h(0.02) + h(0.004) + h(-0.004) + bytes([mode, 0])
    return p


class Lh1Sim:
    """Pulses of two LH1 stations (or one, 60 Hz mode A) seen by ``n`` sensors, with the expected
    angle of every sweep hit.  Station 1 syncs first in each 400k window, station 0 20k later."""

    def __init__(self, n: int = 8, seed: int = 1, single: bool = False, t0: int = 3_000_000_000) -> None:
        self.n = n
        self.rng = random.Random(seed)
        self.single = single
        self.t = t0
        self.bits = {0: [], 1: []}
        for lh, ident in ((0, 0x11110000), (1, 0x22220001)):
            frame = frame_bits(v6(ident, lh), lead_in=3).tolist()
            self.bits[lh] = frame * 6
        self.bit_pos = {0: 0, 1: 0}
        self.expected: dict[tuple[int, int, int, int], float] = {}  # (lh, sensor, axis, ts) -> angle
        self.sweep_targets = [30_000 + 35_000 * i for i in range(n)]  # ticks after the sync start

    def _bit(self, lh: int) -> int:
        b = self.bits[lh][self.bit_pos[lh] % len(self.bits[lh])]
        self.bit_pos[lh] += 1
        return b

    def _sync(self, ts: int, acode: int, out: list) -> int:
        """One sync pulse seen by every sensor; returns the earliest start."""
        base = acode_timing(acode)
        first = None
        for s in range(self.n):
            st = ts + self.rng.randint(0, 30)
            ln = base + self.rng.randint(-60, 60)
            out.append(LightPulse("SIM", st, s, s, ln))
            first = st if first is None else min(first, st)
        return first

    def cycle(self, out: list, *, sweep_len: int = 200) -> None:
        windows = SCHEDULE[:2] if self.single else SCHEDULE
        for off, a1, a0, who, axis in windows:
            w = self.t + off
            if self.single:
                s0 = self._sync(w + 20_000, (a0 & 1) | (self._bit(0) << 1), out)
                starts = {0: s0}
            else:
                s1 = self._sync(w, a1 | (self._bit(1) << 1), out)
                s0 = self._sync(w + 20_000, a0 | (self._bit(0) << 1), out)
                starts = {1: s1, 0: s0}
            ref = starts[who]
            hits = []
            for s in range(self.n):
                tis = self.sweep_targets[s] + self.rng.randint(0, 20_000) + (s * 7919) % 100_000
                ln = sweep_len + self.rng.randint(-30, 30)
                ts = ref + tis - ln // 2
                hits.append(LightPulse("SIM", ts, s, s, ln))
                centre = ts + ln // 2
                self.expected[(who, s, axis, ts)] = (centre - ref - 200_000) * ANGLE_PER_TICK
            hits.sort(key=lambda p: p.timecode)
            out.extend(hits)
        self.t += CYCLE // 2 if self.single else CYCLE

    def run(self, cycles: int, **kw) -> list:
        out: list = []
        for _ in range(cycles):
            self.cycle(out, **kw)
        return out


def decode(pulses, n=8, **kw):
    d = LightDecoder("SIM", n, **kw)
    angles, ootx = [], []
    for p in pulses:
        for r in d.push(p):
            (angles if type(r) is SweepAngle else ootx).append(r)
    return d, angles, ootx


def test_acode_lengths():
    assert [acode_timing(a) for a in range(8)] == [2750 + 500 * a for a in range(8)]
    # the compiled rule the state machine runs (decoder.kernels_lh1), re-exported
    from decoder import kernels_lh1
    assert acode_of_length is kernels_lh1.acode_of_length
    assert acode_of_length(2549) == -1 and acode_of_length(2550) == 0 and acode_of_length(6549) == 7
    assert acode_of_length(6550) == -1
    assert acode_of_length(4300) == 3  # skip 0, data 1, axis 1
    assert all(acode_of_length(acode_timing(a) + d) == a for a in range(8) for d in (-200, 0, 249))


def test_two_station_schedule_angles_exact_and_only_after_lock():
    sim = Lh1Sim()
    pulses = sim.run(240)  # 8 s
    d, angles, ootx = decode(pulses)
    assert len(angles) > 0.9 * len(sim.expected)
    first_angle = min(a.timecode for a in angles)
    for a in angles:
        key = (a.lighthouse, a.sensor, a.axis, a.timecode)
        assert key in sim.expected, key
        assert abs(a.angle - sim.expected[key]) < 1e-12
        assert a.gen == 1 and a.device == "SIM"
    # nothing before the lock: the first 200 pulses are skipped, then 12 syncs and 81 good pulses
    assert first_angle > pulses[200].timecode
    assert d.lh1.locks == 1 and d.lh1.lost == 0 and d.lh1.emitting and not d.lh1.single_60hz
    # both stations and both axes are present
    assert {(a.lighthouse, a.axis) for a in angles} == {(0, 0), (0, 1), (1, 0), (1, 1)}
    # the OOTX stream of each station decodes to its own calibration
    ids = {(e.lighthouse, e.calibration.id, e.calibration.mode) for e in ootx}
    assert ids == {(0, 0x11110000, 0), (1, 0x22220001, 1)}
    assert all(isinstance(e, OotxEvent) and e.gen == 1 for e in ootx)
    st = d.stations
    assert st["lh1:0"]["id"] == 0x11110000 and st["lh1:1"]["id"] == 0x22220001
    assert st["lh1:0"]["ootx_crc_failures"] == 0


def test_single_station_60hz_mode():
    sim = Lh1Sim(single=True, seed=3)
    pulses = sim.run(400)
    d, angles, ootx = decode(pulses)
    assert d.lh1.single_60hz
    assert len(angles) > 0.9 * len(sim.expected)
    for a in angles:
        assert a.lighthouse == 0
        assert abs(a.angle - sim.expected[(a.lighthouse, a.sensor, a.axis, a.timecode)]) < 1e-12
    assert {a.axis for a in angles} == {0, 1}
    assert [e.calibration.id for e in ootx] == [0x11110000]


def test_lost_syncs_are_recovered():
    sim = Lh1Sim(seed=5)
    pulses = sim.run(60)
    # two seconds of darkness, and the stations come back with another phase (e.g. re-synced)
    sim.t += 2 * 48_000_000 + 555_555
    after = sim.run(60)
    d, angles, _ = decode(pulses + after)
    assert d.lh1.lost >= 1 and d.lh1.locks >= 2
    late = [a for a in angles if a.timecode > after[0].timecode]
    assert len(late) > 0.5 * sum(1 for k in sim.expected if k[3] > after[0].timecode)
    for a in angles:
        assert abs(a.angle - sim.expected[(a.lighthouse, a.sensor, a.axis, a.timecode)]) < 1e-12


def test_missed_sync_window_feeds_an_unknown_ootx_bit():
    sim = Lh1Sim(seed=6)
    pulses = sim.run(120)
    # drop every pulse of one station-0 sync late in the run (all sensors missed it)
    target = sim.t - 10 * CYCLE + 400_000 + 20_000
    kept = [p for p in pulses if not (target - 100 <= p.timecode <= target + 200 and p.length > 2000)]
    assert len(kept) == len(pulses) - sim.n
    d, angles, _ = decode(kept)
    assert d.lh1.missed_bits >= 1
    for a in angles:
        err = abs(a.angle - sim.expected[(a.lighthouse, a.sensor, a.axis, a.timecode)])
        if target < a.timecode < target + 400_000:
            # measured from the predicted sync (the last one 400k earlier): off by the sync jitter
            assert 0 < err < 31 * ANGLE_PER_TICK
        else:
            assert err < 1e-12


def test_hits_outside_the_sweep_length_window_are_rejected():
    sim = Lh1Sim(seed=8)
    pulses = sim.run(60)
    # in the last sweeps, one sensor's hit is 20x longer than the others (a reflection)
    bad_keys = set()
    out = []
    for p in pulses:
        if p.sensor == 3 and p.length < 1000 and p.timecode > pulses[-1].timecode - 3 * CYCLE:
            p = p._replace(length=4000, timecode=p.timecode - 1900)
            bad_keys.add(p.timecode)
        out.append(p)
    d, angles, _ = decode(out)
    assert bad_keys and not any(a.sensor == 3 and a.timecode in bad_keys for a in angles)
    assert d.lh1.rejected_hits >= len(bad_keys)


def test_garbage_never_raises_and_is_counted():
    sim = Lh1Sim(seed=9)
    pulses = sim.run(40)
    rng = random.Random(2)
    junk = []
    for p in pulses:
        junk.append(p)
        r = rng.random()
        if r < 0.02:
            junk.append(p._replace(length=float("nan")))
        elif r < 0.04:
            junk.append(p._replace(sensor=99))
        elif r < 0.06:
            junk.append(p._replace(timecode=p.timecode - rng.randint(0, 10**9)))
        elif r < 0.07:
            junk.append(p._replace(timecode=None))
    d = LightDecoder("SIM", 8)
    for p in junk:
        d.push(p)
    c = d.counters
    assert c["rejected_events"] > 0 and c["lh1_bad_sensor"] > 0
    assert d.push(object()) == []


def test_disambiguator_plain_values_api():
    sim = Lh1Sim(seed=4)
    pulses = sim.run(40)
    dis = Lh1Disambiguator(8, device="SIM")
    got = []
    for p in pulses:
        got.extend(r for r in dis.push(p.timecode, p.sensor, p.length) if type(r) is SweepAngle)
    assert got and all(abs(a.angle - sim.expected[(a.lighthouse, a.sensor, a.axis, a.timecode)]) < 1e-12
                       for a in got)


# ------------------------------------------------------------------ real captures vs libsurvive
LH1_CASES = [
    # (recording, lh1_legacy, required share of the oracle's angles matched, max share of extras)
    ("oracle/wireless-tracker.libsurvive.rec.gz", False, 0.999, 0.001),   # RF tracker
    ("oracle/vive_cal.libsurvive.rec.gz", False, 0.999, 0.001),           # HMD + wand over RF
    ("lh1_test_cal.rec.gz", True, 0.999, 0.01),                           # older libsurvive
    ("lh1_test_cal.rec.gz", False, 0.98, 0.01),
]


@pytest.mark.parametrize("rec,legacy,need,extra_max", LH1_CASES,
                         ids=[f"{c[0].split('/')[-1]}-{'legacy' if c[1] else '1.x'}" for c in LH1_CASES])
def test_lh1_angles_match_libsurvive(light_tools, rec, legacy, need, extra_max):
    d = light_tools.decode(rec, lh1_legacy=legacy)
    assert len(d.oracle) > 3000
    share = d.matched_share()
    extra = d.extra()
    assert share >= need, share
    assert len(extra) <= extra_max * len(d.ours), len(extra)
    # every matched angle is within the tolerance; none of ours is far off the oracle's value
    worst = max(abs(d.ours[k] - a) for k, a in d.oracle.items() if k in d.ours)
    assert worst < light_tools.ANGLE_TOLERANCE_RAD
    assert all(-math.pi / 2 <= a <= math.pi / 2 for a in d.ours.values())


def test_lh1_test_cal_extras_are_all_before_libsurvive_started(light_tools):
    """With the legacy rules the only angles the oracle lacks come before its first angle of that
    device: the older libsurvive started reporting later (its calibration start-up), not a
    difference in the decoding."""
    d = light_tools.decode("lh1_test_cal.rec.gz", lh1_legacy=True)
    first = {}
    for k in d.oracle:
        first[k[0]] = min(first.get(k[0], k[5]), k[5])
    extra = d.extra()
    assert extra and all(k[5] < first[k[0]] for k in extra)


PCAP_CASES = [
    ("index-lhv1.pcap.gz", "oracle/index-lhv1.libsurvive.rec.gz"),  # LH2-capable Index HMD, LH1 room
    ("wireless-tracker.pcap.gz", "oracle/wireless-tracker.libsurvive.rec.gz"),
    ("vive_cal.pcap.gz", "oracle/vive_cal.libsurvive.rec.gz"),
]


@pytest.mark.parametrize("pcap,oracle", PCAP_CASES, ids=[c[0] for c in PCAP_CASES])
def test_lh1_angles_from_raw_usb_match_libsurvive(light_tools, pcap, oracle):
    """The USB capture through the whole pipeline: report decoder, then LightDecoder.  The few
    angles on one side only are at the start (the pipeline hands over light from before libsurvive
    detected the generation, so our 200-pulse settling ends a little earlier or later)."""
    d = light_tools.decode_pipeline(pcap, oracle)
    assert len(d.oracle) > 3000
    assert d.matched_share() >= 0.999
    first = {}
    for k in d.oracle:
        first[k[0]] = min(first.get(k[0], k[5]), k[5])
    extra = d.extra()
    assert len(extra) <= 0.01 * len(d.ours)
    assert all(k[5] < first[k[0]] for k in extra)
    missing = [k for k in d.oracle if k not in d.ours]
    assert all(k[5] - first[k[0]] < 48_000_000 for k in missing)  # within the first second


def test_index_hmd_in_an_lh1_room_is_decoded_as_lh1(light_tools):
    """index-lhv1: an Index HMD (28de:2300, "Utah MP", LH2-capable hardware) lit by first-generation
    stations.  The generation follows the light: libsurvive's pulse and angle counts within 0.5 %
    and >= 98 % of its angles within 1e-5 rad."""
    from survive_py.pipeline import open_capture

    pcap = light_tools.path("index-lhv1.pcap.gz")
    oracle = light_tools.read_recording(light_tools.path("oracle/index-lhv1.libsurvive.rec.gz"))
    oracle_pulses = len(oracle.devices["T20"].events)
    assert oracle_pulses > 60000
    cap = open_capture(pcap)
    pulses = angles = 0
    for cols, _ in cap.batches():
        for c in cols:
            if c.device == "T20":
                pulses += len(c) if c.kind == "pulse" else 0
                angles += len(c) if c.kind == "angle" else 0
    gens = {d.name: d.generation for d in cap.router.decoders.values() if d is not None}
    assert gens["T20"] == 1
    assert abs(pulses - oracle_pulses) <= 0.005 * oracle_pulses, (pulses, oracle_pulses)
    d = light_tools.decode_pipeline("index-lhv1.pcap.gz", "oracle/index-lhv1.libsurvive.rec.gz")
    assert len(d.oracle) > 12000
    assert abs(angles - len(d.oracle)) <= 0.005 * len(d.oracle), (angles, len(d.oracle))
    assert d.matched_share() >= 0.98


# ------------------------------------------------------------------ the columnar path
def _pulse_columns(pulses, order0=0):
    import numpy as np

    from decoder.columns import EventColumns
    return EventColumns("pulse", "SIM", np.arange(order0, order0 + len(pulses), dtype=np.int64), {
        "timecode": np.array([p.timecode for p in pulses], np.int64),
        "sensor": np.array([p.sensor for p in pulses], np.int16),
        "hw_sensor": np.array([p.hw_sensor for p in pulses], np.int16),
        "length": np.array([p.length for p in pulses], np.int32)})


def _sim_streams():
    two = Lh1Sim(seed=21).run(120)
    single = Lh1Sim(single=True, seed=22).run(200)
    sim = Lh1Sim(seed=23)
    lost = sim.run(40)
    sim.t += 2 * 48_000_000 + 555_555
    lost += sim.run(40)
    sim = Lh1Sim(seed=24)
    missed = sim.run(80)
    target = sim.t - 10 * CYCLE + 400_000 + 20_000
    missed = [p for p in missed if not (target - 100 <= p.timecode <= target + 200 and p.length > 2000)]
    return {"two": two, "single": single, "lost": lost, "missed": missed}


@pytest.mark.parametrize("name", ["two", "single", "lost", "missed"])
def test_push_columns_equals_push_on_synthetic_schedules(name):
    from decoder.columns import in_order
    pulses = _sim_streams()[name]
    ref, angles, ootx = decode(pulses)
    rng = random.Random(len(pulses))
    for sizes in ((len(pulses),), (1, 2, 3, 50, 999), (4097,)):
        d = LightDecoder("SIM", 8)
        got: list = []
        a = 0
        while a < len(pulses):
            b = min(len(pulses), a + rng.choice(sizes))
            got.extend(in_order(d.push_columns(_pulse_columns(pulses[a:b], a))))
            a = b
        assert [g for g in got if type(g) is SweepAngle] == angles
        assert [g for g in got if type(g) is OotxEvent] == ootx
        assert d.counters == ref.counters and d.stations == ref.stations
