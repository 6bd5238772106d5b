"""OOTX from repeated partial frames (issue 11, item 5): a station repeats its frame back to back, so
repetitions that are each broken (missed syncs = unknown bits, a few flipped bits) are voted bit by
bit, and the CRC32 of the merged frame stays the judge.

* hand-made bit streams: every repetition broken, decoded by the vote with exactly the clean
  calibration; a merged frame that fails its CRC gives nothing; the bits before the first preamble;
  a break in the stream; a station whose calibration changes; bounded state;
* the simulator: an RF LH2 session with 4 stations and 5 % of syncs lost at random (dropped here, or
  by the simulator's ``usb_drop`` fault), every station decoded within two frame lengths, equal to
  the truth; an LH1 schedule with 5 % of the sync flashes lost;
* the shared real capture ``tracker-cal-attempt.pcap.gz`` (4 LH2 stations over RF): all four,
  equal to libsurvive's ``.json``, and when.
"""

from __future__ import annotations

import random
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from decoder import kernels_ootx as KO
from decoder.columns import EventColumns
from decoder.events import OotxEvent
from decoder.light import LightDecoder
from decoder.ootx import BREAK, OotxDecoder, OotxFramer, parse_calibration
from survive_py.simulate.ootx_encode import frame_bits
from tests.conftest import shared_capture


def _bits(payload: bytes, **kw) -> list[int]:
    """The broadcast bits of one frame (the simulator's encoder) as a list."""
    return frame_bits(payload, **kw).tolist()


def _h(x: float) -> bytes:
    return struct.pack("<e", x)


def v6_payload(ident: int = 0x0AA55A5A) -> bytes:
    p = struct.pack("<HI", (37 << 6) | 6, ident) + _h(0.0586) + _h(0.0622) + _h(0.00134) + _h(-0.0079)
    p += bytes([3, 9]) + _h(-0.0019) + _h(0.0036) + struct.pack("<bbb", 0, 127, -4)
    p += _h(2.89) + _h(0.024) + _h(0.0047) + _h(-0.004) + bytes([1, 0])
    assert len(p) == 33
    return p


def v15_payload(ident: int = 0xDAE2E623, channel: int = 10, curve: float = 0.1548) -> bytes:
    p = struct.pack("<HI", (1 << 6) | 15, ident) + _h(0.0) + _h(-0.0062) + _h(-0.0471) + _h(0.046)
    p += bytes([0, 9]) + _h(curve) + _h(0.3488) + struct.pack("<bbb", 0, 127, 0)
    p += _h(1.704) + _h(0.1208) + _h(0.0022) + _h(-0.0032) + bytes([0x80 | channel, 0])
    p += _h(0.4766) + _h(0.9653) + _h(-0.1766) + _h(-0.219) + struct.pack("<H", 0xBEEF)
    assert len(p) == 43
    return p


PAYLOADS = {1: v6_payload, 2: v15_payload}


def data_positions(frame: list[int]) -> list[int]:
    """Indices of the data bits in one frame from ``_bits`` (no lead-in)."""
    assert frame[:18] == [0] * 17 + [1]
    return [i for i in range(18, len(frame)) if (i - 18) % 17 != 16]


def broken_repetitions(frame: list[int], rng: random.Random, *, reps: int = 3, unknown: int = 25,
                       flips: int = 3, shared_unknown: int = 8) -> tuple[list[list[int]], list[set[int]], list[set[int]]]:
    """``reps`` copies of ``frame``, each with ``unknown`` data bits set to -1 and ``flips`` data bits
    (outside the length field) flipped.  The positions are distinct over all copies except that
    copies 0 and 1 share ``shared_unknown`` unknown positions: two copies leave those undecided, the
    third decides them, and every flip is outvoted 2:1."""
    pos = data_positions(frame)
    body = pos[16:]  # the length field is not flipped
    pool = rng.sample(body, reps * (unknown + flips))
    shared = pool[:shared_unknown]
    out, unk_sets, flip_sets = [], [], []
    k = shared_unknown
    for r in range(reps):
        u = set(shared) if r < 2 else set()
        while len(u) < unknown:
            u.add(pool[k])
            k += 1
        f = set(pool[k:k + flips])
        k += flips
        copy = list(frame)
        for i in u:
            copy[i] = -1
        for i in f:
            copy[i] ^= 1
        out.append(copy)
        unk_sets.append(u)
        flip_sets.append(f)
    return out, unk_sets, flip_sets


def vote_progress(frame: list[int], copies: list[list[int]], payload_len: int) -> tuple[int, int]:
    """For the stream of ``copies`` back to back: the stream index after which at most
    ``MAX_GUESS`` data bits (pad excluded) are still undecided by the majority of the copies seen so
    far, and the one after which every data bit is decided correctly."""
    pos = data_positions(frame)
    length = len(frame)
    # an odd payload length has a pad byte, which the CRC does not cover
    pad = set(pos[8 * (2 + payload_len):8 * (3 + payload_len)]) if payload_len & 1 else set()
    ones = {i: 0 for i in pos}
    zeros = {i: 0 for i in pos}
    few = alld = None
    for k, c in enumerate(copies):
        for i in pos:
            if c[i] == 1:
                ones[i] += 1
            elif c[i] == 0:
                zeros[i] += 1
            here = [j for j in pos[16:] if j not in pad and ones[j] == zeros[j]]
            wrong = [j for j in pos[16:] if j not in pad and ones[j] != zeros[j] and (ones[j] > zeros[j]) != (frame[j] == 1)]
            if few is None and len(here) <= KO.MAX_GUESS and k >= 1:
                few = k * length + i
            if alld is None and not here and not wrong:
                alld = k * length + i
    return few, alld


# ------------------------------------------------------------------ hand-made streams
@pytest.mark.parametrize("gen", [1, 2])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_every_repetition_broken_majority_vote_gives_the_clean_calibration(gen, seed):
    payload = PAYLOADS[gen]()
    clean = parse_calibration(payload, gen)
    frame = _bits(payload)
    copies, _, _ = broken_repetitions(frame, random.Random(seed))
    # no single repetition passes its CRC (and filling one's unknown bits from another, as the
    # framer did before, cannot repair a flipped bit)
    for c in copies:
        dec = OotxDecoder(gen)
        assert dec.push_many(np.array(c, np.int64)) == []
        assert dec.crc_failures == 1 and dec.calibration is None
    stream = [b for c in copies for b in c]
    dec = OotxDecoder(gen)
    got = dec.push_many(np.array(stream, np.int64))
    assert len(got) == 1
    i, cal = got[0]
    assert cal == clean and dec.calibration == clean
    f = dec.framer
    assert f.merged_frames == 1 and f.early_frames == 1 and f.ambiguous_merges == 0
    # decoded once the repetitions cover every bit: not before the vote leaves at most MAX_GUESS
    # bits undecided (the CRC tries those), at the latest when every bit is decided
    few, alld = vote_progress(frame, copies, len(payload))
    assert 2 * len(frame) <= few <= i <= alld < 3 * len(frame)
    # the same through the frame layer: the frame says how many repetitions voted
    fr = OotxFramer(len(payload))
    frames = fr.push_many(np.array(stream, np.int64))
    good = [fm for _, fm in frames if fm.crc_ok]
    assert len(good) == 1 and good[0].payload == payload and good[0].repetitions == 3 and good[0].merged
    assert all(not fm.crc_ok for _, fm in frames if fm is not good[0])


@pytest.mark.parametrize("gen", [1, 2])
def test_chunking_does_not_change_the_merge(gen):
    payload = PAYLOADS[gen]()
    frame = _bits(payload)
    copies, _, _ = broken_repetitions(frame, random.Random(9))
    stream = np.array([b for c in copies for b in c] * 2, np.int64)
    ref = OotxFramer(len(payload)).push_many(stream)
    for step in (1, 17, 100):
        fr = OotxFramer(len(payload))
        got = []
        for a in range(0, len(stream), step):
            got += [(a + i, f) for i, f in fr.push_many(stream[a:a + step])]
        assert got == ref
    # repeat counts: a run of unknown bits given as one entry is the same as bit by bit
    bits, counts = [], []
    for b in stream.tolist():
        if b < 0 and bits and bits[-1] < 0:
            counts[-1] += 1
        else:
            bits.append(b)
            counts.append(1)
    fr = OotxFramer(len(payload))
    assert [f for _, f in fr.push_many(np.array(bits), np.array(counts))] == [f for _, f in ref]


def test_merged_frame_that_fails_its_crc_gives_nothing():
    payload = v15_payload()
    frame = _bits(payload)
    rng = random.Random(4)
    copies, unk, _ = broken_repetitions(frame, rng, flips=0)
    # one data bit wrong in the first two copies (the majority is wrong there), another in the
    # third (so that no copy is right on its own, even with its unknown bits filled from another)
    p, q = [i for i in data_positions(frame)[40:] if all(i not in u for u in unk)][:2]
    for c in copies[:2]:
        c[p] ^= 1
    copies[2][q] ^= 1
    stream = [b for c in copies for b in c] * 2
    dec = OotxDecoder(2)
    assert dec.push_many(np.array(stream, np.int64)) == []
    assert dec.calibration is None and dec.crc_failures >= 3 and dec.framer.merge_attempts >= 1
    fr = OotxFramer(43)
    assert not any(f.crc_ok for _, f in fr.push_many(np.array(stream, np.int64)))
    # every repetition carries a wrong CRC: however the bits are voted, nothing passes
    bad = _bits(payload, crc=zlib.crc32(payload) ^ 0x00010000)
    copies, _, _ = broken_repetitions(bad, random.Random(5))
    dec = OotxDecoder(2)
    assert dec.push_many(np.array([b for c in copies for b in c] * 3, np.int64)) == []
    assert dec.calibration is None and dec.framer.frames >= 6


def test_bits_before_the_first_preamble_are_the_previous_repetitions_tail():
    """The stream starts inside a frame (as a device that starts seeing a station does): that tail
    and the first repetition, each incomplete, decode together before the repetition ends."""
    payload = v15_payload()
    frame = _bits(payload)
    rng = random.Random(6)
    first = list(frame)
    late = data_positions(frame)[-60:]
    for i in rng.sample(late, 12):  # the end of the first repetition is missed ...
        first[i] = -1
    tail = list(frame[-200:])  # ... but the stream began 200 bits before its preamble
    stream = tail + first
    assert OotxDecoder(2).push_many(np.array(first, np.int64)) == []
    dec = OotxDecoder(2)
    got = dec.push_many(np.array(stream, np.int64))
    assert [c for _, c in got] == [parse_calibration(payload, 2)]
    assert got[0][0] < len(stream) - 1 and dec.framer.tail_bits > 150 and dec.framer.merged_frames == 1
    # a tail whose sync positions do not line up (a gap before the preamble) is not used
    gap = tail[:-20] + [1, 1, 1] + tail[-20:] + first
    dec = OotxDecoder(2)
    assert dec.push_many(np.array(gap, np.int64)) == [] and dec.framer.tail_bits == 0


def test_break_keeps_the_partial_repetition_and_realigns():
    """Bits lost without being counted (a lost lock) are marked with BREAK: the repetition before
    the mark is kept as it is, and the next one, unknown where the first was seen, completes it."""
    payload = v6_payload()
    frame = _bits(payload)
    pos = data_positions(frame)
    cut = pos[150]
    first = frame[:cut] + [BREAK]  # the rest of this repetition never arrives
    second = list(frame)
    for i in random.Random(7).sample(pos[:150], 20):
        second[i] = -1
    for i in random.Random(8).sample(pos[150:], 2):
        second[i] = -1  # and two bits that no repetition has: the CRC decides them
    dec = OotxDecoder(1)
    got = dec.push_many(np.array(first + second, np.int64))
    assert [c for _, c in got] == [parse_calibration(payload, 1)]
    assert dec.framer.breaks == 1 and dec.framer.merged_frames == 1
    # the same bits without the mark, but shifted by what was lost: that partial repetition never
    # lines up with the next one, and nothing wrong comes out
    shifted = frame[:cut] + frame[cut + 5:cut + 60] + second
    dec = OotxDecoder(1)
    assert all(c == parse_calibration(payload, 1) for _, c in dec.push_many(np.array(shifted, np.int64)))


def test_a_station_whose_calibration_changes_and_bounded_state():
    old, new = v15_payload(curve=0.1548), v15_payload(curve=-0.2)
    rng = random.Random(10)
    stream: list[int] = []
    for _ in range(3):
        stream += _bits(old)
    for _ in range(12):  # the new frame, every repetition with 5 % unknown bits
        f = _bits(new)
        stream += [-1 if rng.random() < 0.05 else b for b in f]
    dec = OotxDecoder(2)
    arrays = (dec.framer._buf, dec.framer._rep, dec.framer._meta, dec.framer._votes, dec.framer._ring, dec.framer._cand)
    sizes = [a.nbytes for a in arrays]
    out = [c for _, c in dec.push_many(np.array(stream, np.int64))]
    assert set(out) == {parse_calibration(old, 2), parse_calibration(new, 2)}
    assert out[:3] == [parse_calibration(old, 2)] * 3 and out[-1] == parse_calibration(new, 2)
    assert sum(1 for c in out if c == parse_calibration(new, 2)) >= 8
    # per station: fixed arrays (about 13 kB), at most REPEATS repetitions kept
    assert [a.nbytes for a in arrays] == sizes and sum(sizes) < 16_000
    assert 1 <= dec.framer.repetitions <= KO.REPEATS


def test_random_bits_never_give_a_frame_that_passes():
    rng = np.random.default_rng(11)
    fr = OotxFramer(43)
    bits = rng.choice(np.array([0, 1, -1]), size=400_000)
    bits[rng.random(len(bits)) < 0.002] = BREAK
    frames = fr.push_many(bits)
    assert not any(f.crc_ok for _, f in frames)
    assert fr.preambles > 0 and fr.repetitions <= KO.REPEATS


# ------------------------------------------------------------------ LH1 schedule, 5 % of syncs lost
def test_lh1_schedule_with_lost_sync_flashes_decodes_both_stations():
    from test_light_lh1 import Lh1Sim, v6

    class DropSim(Lh1Sim):
        """Frames back to back as real stations send them, the stream starting mid-frame, and each
        sync flash lost (no sensor sees it) with probability 5 %."""

        def __init__(self, seed: int) -> None:
            super().__init__(seed=seed)
            self.drop = random.Random(100 + seed)
            for lh, ident in ((0, 0x11110000), (1, 0x22220001)):
                self.bits[lh] = _bits(v6(ident, lh)) * 6
            self.bit_pos = {0: 97, 1: 211}
            self.lost = 0

        def _sync(self, ts, acode, out):
            if self.drop.random() < 0.05:
                self.lost += 1
                return ts
            return super()._sync(ts, acode, out)

    frame_ticks = len(_bits(v6(0, 0))) * 1_600_000 // 4  # 4 bits per station per cycle
    for seed in range(4):
        sim = DropSim(seed)
        pulses = sim.run(190)
        d = LightDecoder("SIM", 8)
        first: dict[int, tuple[int, object]] = {}
        for p in pulses:
            for r in d.push(p):
                if type(r) is OotxEvent:
                    first.setdefault(r.lighthouse, (p.timecode, r.calibration))
        t0 = pulses[0].timecode
        assert sim.lost > 40 and d.lh1.missed_bits >= sim.lost - 5
        assert {lh: c.id for lh, (_, c) in first.items()} == {0: 0x11110000, 1: 0x22220001}
        assert all(t - t0 < 2 * frame_ticks for t, _ in first.values())
        assert all(c == parse_calibration(v6(c.id, lh), 1) for lh, (_, c) in first.items())


# ------------------------------------------------------------------ simulated RF LH2 session
SCENE = """
[capture]
duration_s = 18.6
device = "tracker-rf"
seed = {seed}
truth_hits = false

[[station]]
generation = 2
channel = 0
position = [2.2, 1.6, 2.3]
look_at = [0.0, 0.0, 1.0]

[[station]]
generation = 2
channel = 3
position = [-2.0, 1.9, 2.2]
look_at = [0.0, 0.0, 1.0]

[[station]]
generation = 2
channel = 7
position = [2.1, -1.8, 2.4]
look_at = [0.0, 0.0, 1.0]

[[station]]
generation = 2
channel = 11
position = [-2.2, -1.7, 2.1]
look_at = [0.0, 0.0, 1.0]

[trajectory]
kind = "static"
position = [0.05, -0.1, 1.0]
face_toward = [0.0, 0.0, 3.0]
{faults}
"""
USB_DROP = """
[[fault]]
kind = "usb_drop"
probability = 0.05
endpoint = "light"
"""


def _simulate(tmp: Path, name: str, seed: int, faults: str = "") -> Path:
    from survive_py.simulate.engine import simulate
    from survive_py.simulate.scene import load_scene

    toml = tmp / f"{name}.toml"
    toml.write_text(SCENE.format(seed=seed, faults=faults))
    out = tmp / f"{name}.pcap.gz"
    simulate(load_scene(toml), out)
    return out


@pytest.fixture(scope="module")
def rf_session(tmp_path_factory) -> Path:
    return _simulate(tmp_path_factory.mktemp("ootx_rf"), "lh2-rf4", 11)


@pytest.fixture(scope="module")
def rf_session_usb_drop(tmp_path_factory) -> Path:
    return _simulate(tmp_path_factory.mktemp("ootx_rf_drop"), "lh2-rf4-drop", 12, USB_DROP)


def decode_dropping_syncs(path: Path, p_drop: float, seed: int) -> tuple[dict[int, tuple[int, object]], int, int]:
    """The capture's sync and sweep columns into ``LightDecoder`` with each sync dropped with
    probability ``p_drop``; the first calibration per channel with the timecode of the sync that
    completed it, and (syncs, dropped)."""
    from survive_py.pipeline import open_capture

    rng = np.random.default_rng(seed)
    cap = open_capture(path, light=False)
    decs: dict[str, LightDecoder] = {}
    first: dict[int, tuple[int, object]] = {}
    nsync = ndrop = 0
    for cols, _ in cap.batches():
        for c in cols:
            if c.kind not in ("sync", "sweep"):
                continue
            tc_of: dict[int, int] = {}
            if c.kind == "sync":
                keep = rng.random(len(c)) >= p_drop
                nsync += len(c)
                ndrop += int((~keep).sum())
                tc_of = dict(zip(c.order.tolist(), c.cols["timecode"].tolist()))
                c = EventColumns(c.kind, c.device, c.order[keep], {k: v[keep] for k, v in c.cols.items()})
            ld = decs.get(c.device) or decs.setdefault(c.device, LightDecoder(c.device))
            for oc in ld.push_columns(c)[1:]:
                for o, lh, cal in zip(oc.order.tolist(), oc.cols["lighthouse"].tolist(), oc.cols["calibration"]):
                    first.setdefault(int(lh), (tc_of[o], cal))
    return first, nsync, ndrop


def check_against_truth(path: Path, first: dict[int, tuple[int, object]]) -> list[float]:
    """Every station decoded, equal to the truth, within two frame lengths of the light's start;
    returns when (in frame lengths)."""
    from survive_py.simulate.ootx_encode import frame_bits
    from survive_py.simulate.truth import read_json, truth_paths

    truth = read_json(truth_paths(path)[1])
    light0 = truth["clock"]["light_start_tick"]
    when = []
    assert sorted(first) == sorted(s["channel"] for s in truth["stations"])
    for s in truth["stations"]:
        tc, cal = first[s["channel"]]
        o = s["ootx"]
        assert (cal.gen, cal.id, cal.fw_version, cal.hw_version, cal.mode, cal.unlock_count, cal.faults, cal.nonce) == \
            (2, o["id"], o["fw_version"], o["hw_version"], o["mode"], o["unlock_count"], o["faults"], o["nonce"])
        assert list(cal.accel_dir) == o["accel_dir"] and list(cal.tilt) == o["ootx_tilt"]
        assert cal.to_json_dict() == s["calibration"]
        assert cal == parse_calibration(bytes.fromhex(s["ootx_payload_hex"]), 2)
        frame_len = len(frame_bits(bytes.fromhex(s["ootx_payload_hex"]))) * s["rotor_period_ticks"]
        when.append((tc - light0) / frame_len)
    assert all(0 < w <= 2.0 for w in when), when
    return when


@pytest.mark.parametrize("drop_seed", [0, 1, 2])
def test_simulated_rf_lh2_session_with_5_percent_syncs_lost(rf_session, drop_seed):
    first, nsync, ndrop = decode_dropping_syncs(rf_session, 0.05, drop_seed)
    assert 0.04 < ndrop / nsync < 0.06
    check_against_truth(rf_session, first)


def test_simulated_rf_lh2_session_with_the_simulators_usb_drop_fault(rf_session_usb_drop):
    from survive_py.simulate.truth import read_json, truth_paths

    truth = read_json(truth_paths(rf_session_usb_drop)[1])
    assert any(f.get("kind") == "usb_drop" for f in truth["faults"])
    first, nsync, ndrop = decode_dropping_syncs(rf_session_usb_drop, 0.0, 0)
    assert ndrop == 0
    check_against_truth(rf_session_usb_drop, first)


# ------------------------------------------------------------------ the shared real capture
def _printed_equal(ours: float, printed: str) -> bool:
    dec = len(printed.split(".")[1]) if "." in printed else 0
    return f"{ours:.{dec}f}" == printed


JSON_FIELDS = {"fcalphase": "phase", "fcaltilt": "tilt", "fcalcurve": "curve", "fcalgibpha": "gibphase",
               "fcalgibmag": "gibmag", "fcalogeephase": "ogeephase", "fcalogeemag": "ogeemag"}


def test_tracker_cal_attempt_all_four_stations_early():
    """4 LH2 stations over RF with occlusions: before the repetitions were merged, the stations
    decoded at 20.5, 22.7, 23.1 and 26.5 s; each of three is now decoded one frame length (8.8 s)
    after the light starts, from the tail before its first preamble and its first repetition."""
    from solver.station_config import parse_libsurvive_json_text
    from survive_py.pipeline import open_capture

    path = shared_capture("tracker-cal-attempt.pcap.gz")
    cap = open_capture(path)
    assert {e.calibration.id for e in cap.events(["ootx"])} == {282585023, 1083618720, 2765867172, 3398739638}
    cap = open_capture(path)
    t0 = last = None
    when: dict[int, float] = {}
    cals = {}
    for e in cap.events():
        if e.kind == "ootx":
            when.setdefault(e.calibration.id, (last - t0) / 48e6)
            cals.setdefault(e.calibration.id, (e.lighthouse, e.calibration))
            continue
        tc = getattr(e, "timecode", None)
        if isinstance(tc, int):
            t0 = tc if t0 is None else t0
            last = tc
    doc = parse_libsurvive_json_text(Path(str(path) + ".json").read_text())
    blocks = {k: v for k, v in doc.items() if k.startswith("lighthouse") and isinstance(v, dict)}
    assert len(blocks) == 4
    for name, b in blocks.items():
        ident = int(b["id"]) & 0xFFFFFFFF
        assert ident in cals, f"{name} id {ident} not decoded"
        lh, cal = cals[ident]
        assert cal.mode == lh == int(b["mode"])
        j = cal.to_json_dict()
        for jf, of in JSON_FIELDS.items():
            for axis in (0, 1):
                assert _printed_equal(j[of][axis], b[jf][axis]), (name, jf, axis, j[of][axis], b[jf][axis])
    # when (seconds into the capture): channel 7 is occluded for 0.7 s in its first repetitions, so
    # its positions missed twice are covered by the third
    times = sorted(when.values())
    assert times[2] < 11.0 and times[3] < 26.0, when
