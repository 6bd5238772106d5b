"""Round trip: a noise-free simulated capture, decoded by the project's pipeline, gives back every
angle the truth says the wire encodes and every OOTX field, for LH1 and LH2, wired and RF.

Angle bounds (facts of the hardware's clocks, not tolerances of the simulator):
* the decoded angle equals the truth's *wire* angle (the angle the quantised timing encodes) to
  1e-9 rad -- except LH2 hits of a channel's first rotor turn, which the decoder (like
  libsurvive) measures with the nominal period before a sync interval is known;
* the wire angle is within half a timing quantum of the *model* angle: LH1 hit centres are whole
  ticks (pi/400000 = 7.85 urad per tick, so 3.93 urad), LH2 hits half ticks (2 pi/period per tick,
  so 1.64 urad on channel 0).  1e-6 rad against the continuous model is finer than the clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from survive_py.simulate.lh2_timing import rotor_period_ticks

from sim_helpers import decode, run_scene, truth_hits

CASES = [("lh1-static", "tracker-wired", 4.0), ("lh1-static", "tracker-rf", 4.0),
         ("lh2-static", "tracker-wired", 9.5), ("lh2-static", "tracker-rf", 9.5)]


@pytest.fixture(scope="module", params=CASES, ids=[f"{s}-{d}" for s, d, _ in CASES])
def case(request, tmp_path_factory):
    scene, device, dur = request.param
    out = tmp_path_factory.mktemp("rt") / f"{scene}-{device}.pcap.gz"
    res = run_scene(scene, out, noise=False, device=device, duration=dur)
    return res, out, decode(out), truth_hits(out)


def test_every_decoded_angle_is_a_true_hit(case):
    res, out, ev, (doc, H) = case
    lh_of = {s["index"]: s["lighthouse"] for s in doc["stations"]}
    sweep = np.flatnonzero(H["kind"] == 0)
    key = {(lh_of[int(H["station"][i])], int(H["axis"][i]), int(H["sensor"][i]), int(H["tick"][i])): i for i in sweep}
    gen = doc["generation"]
    first_turn_end = {}
    if gen == 2:
        for s in doc["stations"]:
            syncs = H["tick"][(H["kind"] == 2) & (H["station"] == s["index"])]
            first_turn_end[s["lighthouse"]] = int(syncs.min()) + rotor_period_ticks(s["channel"])
    angles = ev.get("angle", [])
    assert len(angles) > 1000
    d_wire, d_model, first = [], [], []
    for a in angles:
        i = key.get((a.lighthouse, a.axis, a.sensor, a.timecode))
        assert i is not None, f"decoded angle with no true hit: {a}"
        if gen == 2 and a.timecode < first_turn_end[a.lighthouse]:
            first.append(abs(a.angle - H["angle_wire_rad"][i]))
            continue
        d_wire.append(abs(a.angle - H["angle_wire_rad"][i]))
        d_model.append(abs(H["angle_wire_rad"][i] - H["angle_model_rad"][i]))
    assert max(d_wire) < 1e-9
    if gen == 1:
        quantum_half = math.pi / 400_000 / 2
    else:
        quantum_half = 2 * math.pi / min(rotor_period_ticks(s["channel"]) for s in doc["stations"]) / 4
    assert max(d_model) <= quantum_half + 1e-12
    if first:
        assert max(first) < 5e-6  # nominal vs measured period: 0.6 ppm of the rotor angle
    # and nearly every true hit after the decoder's lock was decoded
    t_lock = min(a.timecode for a in angles)
    after = sweep[(H["tick"][sweep] > t_lock)]
    assert len(angles) >= 0.93 * len(after)


def test_ootx_fields_exact(case):
    res, out, ev, (doc, H) = case
    got = {(o.gen, o.lighthouse): o.calibration for o in ev.get("ootx", [])}
    assert len(got) == len(doc["stations"])
    for s in doc["stations"]:
        c = got[(s["generation"], s["lighthouse"])]
        o = s["ootx"]
        assert (c.id, c.fw_version, c.hw_version, c.mode, list(c.accel_dir)) == \
            (o["id"], o["fw_version"], o["hw_version"], o["mode"], o["accel_dir"])
        assert list(c.tilt) == o["ootx_tilt"]
        cal = c.to_json_dict()
        for name, v in s["calibration"].items():
            assert list(cal[name]) == v, name
        if s["generation"] == 2:
            assert c.nonce == o["nonce"]


def test_no_light_lost_in_transport(case):
    """Every light event the device produced reached the decoder (no drops in a clean scene)."""
    res, out, ev, (doc, H) = case
    n_wire = len(ev.get("pulse", [])) if doc["generation"] == 1 else len(ev.get("sweep", []))
    truth_n = int(np.sum(H["kind"] != 2)) if doc["generation"] == 1 else int(np.sum(H["kind"] == 0))
    cap = ev["_capture"][0]
    skipped = sum(v for d in cap.router.decoders.values() if d is not None
                  for k, v in d.counters.items() if k == "pulses_during_gen_detect")
    assert n_wire + skipped == truth_n
