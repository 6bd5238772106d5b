"""LH1 (Vive 1.0 base stations): sync flashes and laser sweeps as raw pulses (start, length).

Schedule (protocol reference section 2; ``decoder.lh1_disambiguator``), windows of 400 000
ticks: two stations (B = ``lighthouse`` 1, the master, and C = ``lighthouse`` 0) flash their sync
20 000 ticks apart, B first, then one rotor sweeps for the rest of the window::

    window 0: B acode 4 (skip), C acode 0 -> C sweeps x     window 2: B acode 0, C acode 4 -> B sweeps x
    window 1: B acode 5 (skip), C acode 1 -> C sweeps y     window 3: B acode 1, C acode 5 -> B sweeps y

A single station (mode A) flashes at offset 20 000 of every window and sweeps x, y alternately
(cycle 800 000 ticks).  ``acode = skip << 2 | data << 1 | axis``; the data bit is the station's next
OOTX bit (every sync of a station carries one, skip syncs too).

Timing: a sync pulse is ``2750 + 500 * acode`` ticks plus a range/incidence dependent change
(``-140 + 45 ln(I / I_threshold)``, within -150..150 ticks, as the real captures show), starting at the flash (plus a half-normal 15-tick
jitter with noise).  A sweep hit's centre is at ``T_ref + 200000 + angle * 400000 / pi`` ticks,
``T_ref`` = the earliest start of the sweeping station's sync pulses in that window as the device
saw them (what the decoder measures its ``timeinsweep`` from), so the wire encodes exactly the
angle the model gives (up to the tick: 7.85 urad).  Pulse length = ``250 * sqrt(2 ln(I /
I_threshold))`` ticks (a Gaussian beam crossing the detection threshold; ~520 ticks at 2 m
head-on); ``I`` includes a per-sensor sensitivity (log-normal, sigma 0.3, fixed per seed).

A Watchman (RF) reports a sync flash from only one to three sensors (as real RF captures show);
a wired tracker from every sensor that sees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from decoder.timecode import TICKS_PER_SECOND
from survive_py.simulate.faults import (
    FLAG_NO_SYNC_REFERENCE,
    FLAG_REFLECTION,
    FLAG_SPURIOUS,
    Faults,
)
from survive_py.simulate.sweeps import DeviceGeometry, flash, sweep
from survive_py.simulate.truth import KIND_SWEEP, KIND_SYNC_PULSE, HitRows
from survive_py.simulate.visibility import INTENSITY_THRESHOLD

WINDOW_TICKS = 400_000
SYNC_GAP_TICKS = 20_000
TIMECENTER_TICKS = 200_000
TICKS_PER_RAD = 400_000 / math.pi
BEAM_TICKS = 250.0
SYNC_EXTRA_TICKS_PER_LN = 45.0
SYNC_EXTRA_MIN = -150
SYNC_EXTRA_MAX = 150
SYNC_EXTRA_OFFSET = -140.0
SYNC_JITTER_TICKS = 15.0
MIN_PULSE_TICKS = 10

# acodes (without the data bit) of the master (B) and the slave (C) per window of the cycle
_B_ACODES = (4, 5, 0, 1)
_C_ACODES = (0, 1, 4, 5)


def acode_length(acode: int) -> int:
    return 2750 + 500 * acode


def sweep_length(intensity: np.ndarray) -> np.ndarray:
    x = np.log(np.maximum(intensity, INTENSITY_THRESHOLD * 1.0001) / INTENSITY_THRESHOLD)
    return np.maximum(np.rint(BEAM_TICKS * np.sqrt(2.0 * x)), MIN_PULSE_TICKS).astype(np.int64)


def sync_extra(intensity: np.ndarray) -> np.ndarray:
    x = np.log(np.maximum(intensity, INTENSITY_THRESHOLD) / INTENSITY_THRESHOLD)
    return np.clip(np.rint(SYNC_EXTRA_OFFSET + SYNC_EXTRA_TICKS_PER_LN * x), SYNC_EXTRA_MIN, SYNC_EXTRA_MAX).astype(np.int64)


@dataclass
class Lh1Pulse:
    start: int
    length: int
    hw: int
    row: int


def simulate_lh1(geo: DeviceGeometry, traj, sims, faults: Faults, rows: HitRows, rng: np.random.Generator,
                 t_begin: int, t_end: int, cycle0: int, *, rf: bool, noise: bool, sigma_rad: float,
                 hw_of: np.ndarray) -> list[Lh1Pulse]:
    """All LH1 pulses the device sees with ticks in [t_begin, t_end).  ``sims`` are the engine's
    stations (``.spec``, ``.cal``, ``.stream``); ``cycle0`` a tick where a cycle starts."""
    pulses: list[Lh1Pulse] = []
    two = len(sims) == 2
    by_mode = {s.spec.mode: s for s in sims}
    bits_sent = {s.spec.index: 0 for s in sims}
    w = -((cycle0 - t_begin) // WINDOW_TICKS)
    S = len(geo.points)
    while True:
        W = cycle0 + w * WINDOW_TICKS
        if W >= t_end:
            break
        c = w % 4 if two else w % 2
        w += 1
        syncs = []
        if two:
            syncs.append((by_mode[1], W, _B_ACODES[c]))
            syncs.append((by_mode[2], W + SYNC_GAP_TICKS, _C_ACODES[c]))
            sweeper, axis = (by_mode[2], c) if c < 2 else (by_mode[1], c - 2)
        else:
            syncs.append((sims[0], W + SYNC_GAP_TICKS, c))
            sweeper, axis = sims[0], c
        ref: dict[int, int] = {}
        nominal: dict[int, int] = {}
        for sim, T, base in syncs:
            st = sim.spec
            t_s = geo.seconds(np.array([T]))[0]
            if not faults.station_on(st, t_s):
                continue
            k = bits_sent[st.index]
            bits_sent[st.index] = k + 1
            bit = sim.stream.bit(k)
            acode = base | (bit << 1)
            nominal[st.index] = T
            if T < t_begin:
                continue
            T_ws = faults.station_pose(st, t_s)
            vis, inten = flash(geo, traj, st, T_ws, T, faults)
            idx = np.flatnonzero(vis)
            if rf and len(idx):
                keep = min(len(idx), 1 + int(rng.integers(0, 3)))
                idx = idx[np.argsort(-inten[idx], kind="stable")[:keep]]
            if not len(idx):
                continue
            lengths = acode_length(acode) + sync_extra(inten[idx])
            jit = np.abs(rng.normal(0, SYNC_JITTER_TICKS, len(idx))) if noise else np.zeros(len(idx))
            starts = T + np.rint(jit).astype(np.int64)
            ref[st.index] = int(starts.min())
            for s, st0, ln in zip(idx, starts, lengths):
                r = rows.add(kind=KIND_SYNC_PULSE, station=st.index, lighthouse=st.lighthouse, axis=acode & 1,
                             sensor=int(s), hw_sensor=int(hw_of[s]), tick=int(st0), length=int(ln),
                             ootx_bit=bit, acode=acode)
                pulses.append(Lh1Pulse(int(st0), int(ln), int(hw_of[s]), r))
        st = sweeper.spec
        if st.index not in nominal:
            continue
        T_sync = nominal[st.index]
        t_s = geo.seconds(np.array([T_sync]))[0]
        T_ref = ref.get(st.index, T_sync)
        flags0 = 0 if st.index in ref else FLAG_NO_SYNC_REFERENCE

        def time_of_angle(a, _T=T_sync):
            return _T + TIMECENTER_TICKS + a * TICKS_PER_RAD

        T_ws = faults.station_pose(st, t_s)
        sources = [(None, 0)] + [(m, FLAG_REFLECTION) for m in faults.mirrors_for(st)]
        for mirror, flag in sources:
            res = sweep(geo, traj, st, sweeper.cal, T_ws, axis, time_of_angle, T_sync + TIMECENTER_TICKS, faults, mirror)
            idx = np.flatnonzero(res.visible)
            if not len(idx):
                continue
            ang = res.angle[idx]
            meas = ang + (rng.normal(0, sigma_rad, len(idx)) if noise and sigma_rad > 0 else 0.0)
            centre = np.rint(time_of_angle(meas)).astype(np.int64)
            lengths = sweep_length(res.intensity[idx])
            starts = centre - lengths // 2
            tis = centre - T_ref
            ok = (starts >= t_begin) & (tis > SYNC_GAP_TICKS) & (tis < 2 * TIMECENTER_TICKS)
            for j in np.flatnonzero(ok):
                s = int(idx[j])
                wire = (int(tis[j]) - TIMECENTER_TICKS) / TICKS_PER_RAD
                r = rows.add(kind=KIND_SWEEP, station=st.index, lighthouse=st.lighthouse, axis=axis, sensor=s,
                             hw_sensor=int(hw_of[s]), tick=int(starts[j]), length=int(lengths[j]),
                             angle_model=float(ang[j]), angle_wire=wire, flags=flags0 | flag)
                pulses.append(Lh1Pulse(int(starts[j]), int(lengths[j]), int(hw_of[s]), r))
    return pulses


def spurious_lh1(rate_hz: float, rows: HitRows, rng: np.random.Generator, t_begin: int, t_end: int,
                 n_sensors: int, hw_of: np.ndarray) -> list[Lh1Pulse]:
    """Random pulses (stray light, sensor glitches) at ``rate_hz``: random sensor, time, 50..600 ticks."""
    n = int(rng.poisson(rate_hz * (t_end - t_begin) / TICKS_PER_SECOND)) if rate_hz > 0 else 0
    out = []
    for _ in range(n):
        s = int(rng.integers(0, n_sensors))
        st = int(rng.integers(t_begin, t_end))
        ln = int(rng.integers(50, 600))
        r = rows.add(kind=KIND_SWEEP, station=-1, lighthouse=-1, axis=-1, sensor=s, hw_sensor=int(hw_of[s]), tick=st,
                     length=ln, flags=FLAG_SPURIOUS)
        out.append(Lh1Pulse(st, ln, int(hw_of[s]), r))
    return out
