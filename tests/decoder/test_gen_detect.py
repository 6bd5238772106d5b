"""decoder.gen_detect: the base-station generation from raw0 pulses (the kernel the report decoder runs)."""

from __future__ import annotations

import random

from decoder import gen_detect as G
from decoder import kernels_usb as K


def _lh1_flashes(n_flashes, sensors, spacing=400_000, seed=1):
    """Sync flashes every ``spacing`` ticks, each seen by ``sensors`` sensors (jittered starts,
    lengths 3500-6000, in report order, not time order), with a sweep hit between flashes."""
    rng = random.Random(seed)
    out = []
    for f in range(n_flashes):
        t0 = 1_000_000 + f * spacing
        hits = [(s, t0 + rng.randint(-15, 15), rng.randint(3500, 6000)) for s in range(sensors)]
        rng.shuffle(hits)
        out += hits
        out.append((rng.randrange(sensors), t0 + 150_000, 300))
    return out


def _run(pulses):
    d = G.GenerationDetector()
    for i, (s, t, ln) in enumerate(pulses):
        if d.push(s, t, ln) != G.UNKNOWN:
            return d.generation, i + 1
    return d.generation, len(pulses)


def test_lh1_seen_by_many_sensors_at_once_is_lh1():
    # 32 sensors per flash: every sensor has its own previous flash 400 000 ticks earlier
    gen, used = _run(_lh1_flashes(40, 32))
    assert gen == G.LH1
    # the LH1_SYNCS + 2-th signature decides: the second flash gives 12 signatures
    assert used == 33 + 12


def test_lh1_single_station_60hz_is_lh1():
    gen, _ = _run(_lh1_flashes(40, 3, spacing=800_000))
    assert gen == G.LH1


def test_lh2_light_is_lh2_after_the_pulse_budget():
    # LH2 rotors turn below 55 Hz: sync-length pulses come > 870 000 ticks apart per sensor
    rng = random.Random(3)
    pulses = [(rng.randrange(16), 1_000_000 + k * 60_000, rng.choice((200, 4000))) for k in range(600)]
    gen, used = _run(pulses)
    assert gen == G.LH2
    assert used == G.LH2_PULSES + 1


def test_wrong_spacing_or_length_is_no_signature():
    assert _run(_lh1_flashes(80, 8, spacing=600_000))[0] == G.LH2
    long_flashes = [(s, t, 7000) for s, t, _ in _lh1_flashes(60, 8)]
    assert _run(long_flashes)[0] == G.LH2


def test_the_report_kernels_share_this_state():
    st = K.new_state()
    assert st[K.S_GEN] == G.UNKNOWN
    for s, t, ln in _lh1_flashes(3, 32):
        G.push(st, K.S_GEN_BASE, s, t, ln)
    assert st[K.S_GEN] == G.LH1
