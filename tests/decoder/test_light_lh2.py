"""LH2 light decoding: synthetic rotors with known answers, and libsurvive's B lines on real wired
and RF captures (oracle: same device, channel, sensor, plane and timecode, angle within 1e-5 rad)."""

from __future__ import annotations

import math
import random
import struct

import pytest

from decoder.events import Lh2Sweep, Lh2Sync, OotxEvent, SweepAngle
from decoder.lh2_angles import ROTOR_HZ, Lh2Processor, nominal_period_ticks
from decoder.light import LightDecoder
from survive_py.simulate.ootx_encode import frame_bits

TWO_PI = 2 * math.pi


def v15(ident: int, channel: int) -> bytes:
    h = lambda x: struct.pack("<e", x)  # noqa: E731
    p = struct.pack("<HI", (2 << 6) | 15, ident) + h(0.0) + h(-0.0074) + h(-0.0471) + h(0.046)
    p += bytes([0, 3]) + h(0.1548) + h(0.3264) + struct.pack("<bbb", 0, 127, -4)
    p += h(2.369) + h(2.7148) + h(-0.0044) + h(-0.0036) + bytes([0x80 | channel, 0])
    p += h(0.4766) + h(0.9653) + h(-0.1766) + h(-0.219) + struct.pack("<H", 7)
    return p


class Lh2Sim:
    """One channel's rotor with a true period a little off nominal; ``n`` sensors per plane at
    fixed plane angles (radians) with a little noise; the OOTX frame repeated on the sync bits."""

    def __init__(self, channel=6, n=6, seed=1, t0=2_000_000_000, period_offset=300) -> None:
        self.ch = channel
        self.period = int(round(nominal_period_ticks(channel))) + period_offset
        self.rng = random.Random(seed)
        self.n = n
        self.t = t0
        self.bits = frame_bits(v15(0xCAFE0000 + channel, channel), lead_in=2).tolist() * 4
        self.k = 0
        self.targets = [(-0.8 + 0.3 * i, 0.7 - 0.25 * i) for i in range(n)]
        self.expected: dict[tuple[int, int, int], float] = {}  # (sensor, plane, tc) -> angle

    def rotation(self, out: list, *, sync=True, plane_angles=None) -> None:
        t = self.t
        if sync:
            out.append(Lh2Sync("SIM", t, self.ch, self.bits[self.k % len(self.bits)], 0))
        self.k += 1
        hits = []
        for s, (a0, a1) in enumerate(plane_angles or self.targets):
            for plane, a in ((0, a0), (1, a1)):
                rotor = a + (TWO_PI / 3 if plane == 0 else 2 * TWO_PI / 3) + self.rng.uniform(-1e-3, 1e-3)
                dt2 = int(rotor / TWO_PI * self.period * 2)  # in half ticks
                tc, half = t + dt2 // 2, dt2 & 1
                hits.append(Lh2Sweep("SIM", tc, self.ch, s, s, half))
        hits.sort(key=lambda e: e.timecode)
        out.extend(hits)
        self.t += self.period

    def run(self, n: int, **kw) -> list:
        out: list = []
        for _ in range(n):
            self.rotation(out, **kw)
        return out


def expected_angle(sync_tc: int, ev: Lh2Sweep, period: float) -> tuple[int, float]:
    dt = ev.timecode - sync_tc + (0.5 if ev.half_clock else 0.0)
    a = TWO_PI * dt / period
    plane = 1 if a > math.pi else 0
    return plane, a - (2 if plane else 1) * TWO_PI / 3


def decode(events, n=8):
    d = LightDecoder("SIM", n)
    angles, ootx = [], []
    for e in events:
        for r in d.push(e):
            (angles if type(r) is SweepAngle else ootx).append(r)
    return d, angles, ootx


def test_nominal_periods_are_the_16_channels():
    table = [959000, 957000, 953000, 949000, 947000, 943000, 941000, 939000,
             937000, 929000, 919000, 911000, 907000, 901000, 893000, 887000]
    assert len(ROTOR_HZ) == 16
    assert [round(nominal_period_ticks(c), -3) for c in range(16)] == table


def test_angles_planes_and_period_refined_from_syncs():
    sim = Lh2Sim()
    events = sim.run(60)
    d, angles, _ = decode(events)
    last_sync, n_checked = None, 0
    by_key = {(a.sensor, a.axis, a.timecode): a for a in angles}
    for e in events:
        if type(e) is Lh2Sync:
            prev, last_sync = last_sync, e.timecode
            continue
        if prev is None:  # before two syncs the nominal period is used
            continue
        plane, want = expected_angle(last_sync, e, sim.period)
        got = by_key[(e.sensor, plane, e.timecode)]
        assert abs(got.angle - want) < 1e-9
        assert got.gen == 2 and got.lighthouse == sim.ch
        n_checked += 1
    assert n_checked > 500
    ch = d.lh2.channels[sim.ch]
    assert ch.period_ticks() == pytest.approx(sim.period, abs=1e-6)
    # the refinement matters: the nominal period would be 0.3k ticks off, i.e. ~1e-3 rad at 60 deg
    assert abs(nominal_period_ticks(sim.ch) - sim.period) > 250
    # plane angles come back near the simulated ones
    for s, (a0, a1) in enumerate(sim.targets):
        got0 = [a.angle for a in angles if a.sensor == s and a.axis == 0]
        got1 = [a.angle for a in angles if a.sensor == s and a.axis == 1]
        assert abs(sum(got0) / len(got0) - a0) < 2e-3 and abs(sum(got1) / len(got1) - a1) < 2e-3


def test_missed_syncs_feed_unknown_ootx_bits_and_whole_rotations_are_removed():
    sim = Lh2Sim(channel=10, seed=2)
    events = sim.run(30)
    gap: list = []
    sim.rotation(gap, sync=False)   # this rotation's sync is lost; its sweeps still arrive
    sim.rotation(gap, sync=False)
    events += gap + sim.run(30)
    d, angles, _ = decode(events)
    ch = d.lh2.channels[10]
    assert ch.skipped_syncs == 2 and ch.ootx.framer.unknown_bits == 2
    # the sweeps of the sync-less rotations are one / two rotations after the last sync
    got = {(a.sensor, a.axis, a.timecode): a.angle for a in angles}
    for e in gap:
        sync_tc = sim.t - 32 * sim.period  # the last sync before the gap
        k = (e.timecode - sync_tc) // sim.period
        plane, want = expected_angle(sync_tc + k * sim.period, e, sim.period)
        assert abs(got[(e.sensor, plane, e.timecode)] - want) < 1e-6


def test_sync_more_than_1hz_off_is_rejected_and_long_silence_resets():
    p = Lh2Processor("SIM")
    per = nominal_period_ticks(0)
    t = 1_000_000
    p.sync(t, 0, 1)
    p.sync(t + int(per), 0, 1)
    ch = p.channels[0]
    assert ch.syncs == 2 and ch.bad_syncs == 0
    p.sync(t + int(per) + int(per * 0.96), 0, 1)  # 2 Hz fast
    assert ch.bad_syncs == 1 and ch.last_sync == t + int(per)
    p.sync(t + int(per) + int(per * 15.5), 0, 1)  # 15.5 rotations later: rejected and restarted
    assert ch.sync_resets == 1 and ch.last_sync == -1
    assert p.sweep(t + int(per) * 20, 0, 1, 0) is None and ch.no_sync_sweeps == 1


def test_near_the_middle_the_plane_follows_the_recent_hits():
    sim = Lh2Sim(channel=3, seed=4, n=4)
    # the device turns so that its sensors move from 0.85 to 1.10 rad on plane 0 (rotor angle
    # from 0.93*pi to 1.0*pi): near the middle each hit is placed by the recent plane means
    events: list = []
    for k in range(60):
        a0 = 0.85 + 0.25 * k / 59
        sim.rotation(events, plane_angles=[(a0 + 0.01 * i, -0.3) for i in range(4)])
    d, angles, _ = decode(events)
    late = [a for a in angles if a.axis == 0 and a.timecode > sim.t - 3 * sim.period]
    assert late and all(a.angle > 1.05 for a in late)  # past pi on the rotor, still plane 0
    assert d.lh2.channels[3].ambiguous_sweeps == 0
    last = sim.t - sim.period
    # a hit at rotor angle pi + 0.03: naively plane 1, but it lies near plane 0's recent mean
    tc = last + int((math.pi + 0.03) / TWO_PI * sim.period)
    r = d.push(Lh2Sweep("SIM", tc, 3, 0, 0, 0))
    assert len(r) == 1 and r[0].axis == 0 and r[0].angle > math.pi / 3
    # one at pi - 0.01 that matches neither plane's mean is dropped (not guessed)
    other = Lh2Sim(channel=3, seed=5, n=4)
    d2, _, _ = decode(other.run(20))
    tc2 = other.t - other.period + int((math.pi - 0.01) / TWO_PI * other.period)
    assert d2.push(Lh2Sweep("SIM", tc2, 3, 0, 0, 0)) == []
    assert d2.lh2.channels[3].ambiguous_sweeps == 1


def test_ootx_per_channel_and_repeats_counted():
    a = Lh2Sim(channel=0, seed=6)
    b = Lh2Sim(channel=13, seed=7, t0=a.t + 123_457)
    ea, eb = a.run(1200), b.run(1200)
    merged = sorted(ea + eb, key=lambda e: e.timecode)
    d, angles, ootx = decode(merged)
    assert {(e.lighthouse, e.calibration.id, e.calibration.channel) for e in ootx} == {
        (0, 0xCAFE0000, 0), (13, 0xCAFE000D, 13)}
    assert all(isinstance(e, OotxEvent) and e.gen == 2 for e in ootx) and len(ootx) == 2
    assert d.ootx_repeats >= 2  # the frame repeats; the same calibration is not emitted again
    st = d.stations
    assert st["lh2:ch0"]["id"] == 0xCAFE0000 and st["lh2:ch13"]["channel"] == 13
    assert st["lh2:ch13"]["calibration"]["ogeemag"] == [struct.unpack("<e", struct.pack("<e", x))[0]
                                                         for x in (-0.1766, -0.219)]
    assert {a.lighthouse for a in angles} == {0, 13}


def test_garbage_never_raises_and_is_counted():
    sim = Lh2Sim(seed=8)
    events = sim.run(10)
    junk = []
    for e in events:
        junk.append(e)
        junk.append(e._replace(timecode=None))
        junk.append(e._replace(channel=99))
        if type(e) is Lh2Sweep:
            junk.append(e._replace(sensor=77))
            junk.append(e._replace(timecode=e.timecode - 10**8))
    d = LightDecoder("SIM", 8)
    for e in junk:
        d.push(e)
    c = d.counters
    assert c["rejected_events"] > 0 and c["lh2_bad_channel"] > 0


# ------------------------------------------------------------------ real captures vs libsurvive
LH2_CASES = [
    ("oracle/lh2_test_cal.libsurvive.rec.gz", 0),          # wired Index controller, 2 stations
    ("oracle/tracker-gen2-wired-buttons.libsurvive.rec.gz", 0),
    ("tracker-cal-attempt.rec.gz", 0),                     # RF tracker, 4 stations
    ("haagh-tracking.rec.gz", 0),                          # 2 Knuckles + tracker
    ("lh2_test_cal.rec.gz", 1),                            # truncated: its last B line is cut off
]


@pytest.mark.parametrize("rec,extra_allowed", LH2_CASES, ids=[c[0].split("/")[-1] for c in LH2_CASES])
def test_lh2_angles_match_libsurvive(light_tools, rec, extra_allowed):
    d = light_tools.decode(rec)
    assert len(d.oracle) > 1000
    assert d.matched_share() >= 0.999
    assert len(d.extra()) <= extra_allowed
    worst = max(abs(d.ours[k] - a) for k, a in d.oracle.items() if k in d.ours)
    assert worst < light_tools.ANGLE_TOLERANCE_RAD


LH2_PCAP_CASES = [
    ("lh2_test_cal.pcap.gz", "oracle/lh2_test_cal.libsurvive.rec.gz", 0.0),
    ("tracker-gen2-wired-buttons.pcap.gz", "oracle/tracker-gen2-wired-buttons.libsurvive.rec.gz", 0.0),
    # RF: libsurvive 1.1.21 decodes no light from this pcap; the newer libsurvive's re-decoding
    # (tracker-cal-attempt.rec.gz) is the oracle.  Our extras are its first and last few ms.
    ("tracker-cal-attempt.pcap.gz", "tracker-cal-attempt.rec.gz", 0.001),
]


@pytest.mark.parametrize("pcap,oracle,extra_share", LH2_PCAP_CASES, ids=[c[0] for c in LH2_PCAP_CASES])
def test_lh2_angles_from_raw_usb_match_libsurvive(light_tools, pcap, oracle, extra_share):
    d = light_tools.decode_pipeline(pcap, oracle)
    assert len(d.oracle) > 1000
    assert d.matched_share() >= 0.999
    assert len(d.extra()) <= extra_share * len(d.ours)


# ------------------------------------------------------------------ the columnar path
def _columns(events):
    import numpy as np

    from decoder.columns import EventColumns
    syncs = [(i, e) for i, e in enumerate(events) if type(e) is Lh2Sync]
    sweeps = [(i, e) for i, e in enumerate(events) if type(e) is Lh2Sweep]
    out = []
    for kind, rows in (("sync", syncs), ("sweep", sweeps)):
        if not rows:
            continue
        fields = [f for f in type(rows[0][1])._fields if f != "device"]
        out.append(EventColumns(kind, "SIM", np.array([i for i, _ in rows], np.int64),
                                {f: np.array([getattr(e, f) for _, e in rows], np.int64) for f in fields}))
    return out


def test_push_columns_equals_push_on_synthetic_rotors():
    from decoder.columns import EventColumns, in_order
    a = Lh2Sim(channel=0, seed=31)
    b = Lh2Sim(channel=13, seed=32, t0=a.t + 123_457)
    events = sorted(a.run(900) + b.run(900), key=lambda e: e.timecode)
    gap: list = []
    b.rotation(gap, sync=False)
    events += gap + b.run(20)
    sim = Lh2Sim(channel=3, seed=33, n=4)
    for k in range(60):  # hits near the middle: the plane follows the recent means
        a0 = 0.85 + 0.25 * k / 59
        sim.rotation(events, plane_angles=[(a0 + 0.01 * i, -0.3) for i in range(4)])
    ref, angles, ootx = decode(events)
    assert ootx and angles
    cols = _columns(events)
    rng = random.Random(5)
    for step in (len(events), 1, 7, 1000):
        d = LightDecoder("SIM", 8)
        got: list = []
        lo = 0
        while lo < len(events):
            hi = lo + (step if step != 7 else rng.randint(1, 40))
            part = []
            for c in cols:
                m = (c.order >= lo) & (c.order < hi)
                if m.any():
                    part.append(EventColumns(c.kind, c.device, c.order[m], {f: v[m] for f, v in c.cols.items()}))
            got.extend(in_order(d.push_columns(*part[::-1])))  # sweeps first: merged by order anyway
            lo = hi
        assert [g for g in got if type(g) is SweepAngle] == angles
        assert [g for g in got if type(g) is OotxEvent] == ootx
        assert d.counters == ref.counters and d.stations == ref.stations
