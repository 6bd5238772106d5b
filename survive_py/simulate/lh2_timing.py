"""LH2 (SteamVR 2.0 base stations): rotor turns as raw1 sync and sweep words.

A station on channel ``c`` turns its rotor once every ``P = int(48e6 / ROTOR_HZ[c])`` ticks (an
exact integer: the period libsurvive and ``decoder.lh2_angles`` predict, so that even the turns
whose sync the device missed are removed exactly).  Turn ``k`` starts at ``S_k = phase + k P``;
the device reports a SYNC word at ``S_k`` carrying the station's next OOTX bit (one per turn,
whether or not the device sees it) when it sees any light of that turn, emitted in the stream
just before that turn's first hit.  A sensor is hit by plane ``j`` (0, 1) when the rotor angle is
``A = angle_j + 2 pi (j + 1) / 3`` (``solver.model_lh2``: straight ahead at 120 and 240 deg), at
``S_k + A / (2 pi) P`` ticks, quantised to half a tick (the half-clock bit): the decoder's
``A = 2 pi (t - S_k) / P`` gives the angle back to within 0.25 tick (1.6 urad on channel 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from decoder.lh2_angles import ROTOR_HZ
from decoder.timecode import TICKS_PER_SECOND
from survive_py.simulate.faults import FLAG_REFLECTION, FLAG_SPURIOUS, Faults
from survive_py.simulate.sweeps import DeviceGeometry, sweep
from survive_py.simulate.truth import KIND_SWEEP, KIND_SYNC_WORD, HitRows

TWO_PI = 2.0 * math.pi


def rotor_period_ticks(channel: int) -> int:
    """Rotor period of ``channel`` in ticks, an integer (channel 0: 958 999)."""
    return int(TICKS_PER_SECOND / ROTOR_HZ[channel])


@dataclass
class Lh2Word:
    emit: float  # device tick at which the word enters the stream
    order: int
    channel: int
    kind: int  # KIND_SYNC_WORD or KIND_SWEEP
    tick: int  # sync: tick; sweep: half ticks
    value: int  # sync: ootx bit; sweep: hw sensor
    row: int


def simulate_lh2(geo: DeviceGeometry, traj, sims, faults: Faults, rows: HitRows, rng: np.random.Generator,
                 t_begin: int, t_end: int, *, noise: bool, sigma_rad: float, hw_of: np.ndarray) -> list[Lh2Word]:
    words: list[Lh2Word] = []
    order = 0
    for sim in sims:
        st = sim.spec
        P = rotor_period_ticks(st.channel)
        on_s = faults.power_on_s.get(st.index, -math.inf)
        on_tick = geo.tick0 + on_s * TICKS_PER_SECOND if math.isfinite(on_s) else -math.inf
        k_first = math.ceil((max(t_begin, on_tick) - st.phase_ticks) / P)
        k_on = math.ceil((on_tick - st.phase_ticks) / P) if math.isfinite(on_tick) else None
        k = k_first
        while True:
            S_k = st.phase_ticks + k * P
            if S_k + P > t_end:
                break
            bit = sim.stream.bit(k - (k_on if k_on is not None else k_first) + sim.stream_offset)
            t_s = float(geo.seconds(np.array([S_k]))[0])
            T_ws = faults.station_pose(st, t_s)
            hits = []
            for plane in (0, 1):
                off = TWO_PI * (plane + 1) / 3.0

                def time_of_angle(a, _S=S_k, _off=off):
                    return _S + (a + _off) / TWO_PI * P

                sources = [(None, 0)] + [(m, FLAG_REFLECTION) for m in faults.mirrors_for(st)]
                for mirror, flag in sources:
                    res = sweep(geo, traj, st, sim.cal, T_ws, plane, time_of_angle, time_of_angle(0.0), faults, mirror)
                    idx = np.flatnonzero(res.visible)
                    if not len(idx):
                        continue
                    ang = res.angle[idx]
                    meas = ang + (rng.normal(0, sigma_rad, len(idx)) if noise and sigma_rad > 0 else 0.0)
                    half = np.rint(2.0 * time_of_angle(meas)).astype(np.int64)
                    dt = half / 2.0 - S_k
                    ok = (dt > 0) & (dt < P)
                    for j in np.flatnonzero(ok):
                        s = int(idx[j])
                        n = int(half[j])
                        d_ticks = (n >> 1) - S_k
                        t_sec = d_ticks / TICKS_PER_SECOND + (n & 1) * 0.5 / TICKS_PER_SECOND
                        wire = t_sec / (P / TICKS_PER_SECOND) * TWO_PI - off
                        hits.append((n, plane, s, float(ang[j]), wire, flag))
            if hits:
                hits.sort()
                r = rows.add(kind=KIND_SYNC_WORD, station=st.index, lighthouse=st.channel, axis=-1, sensor=-1,
                             hw_sensor=-1, tick=S_k, ootx_bit=bit)
                first = hits[0][0] / 2.0
                words.append(Lh2Word(first - 0.25, order, st.channel, KIND_SYNC_WORD, S_k, bit, r))
                order += 1
                for n, plane, s, ang, wire, flag in hits:
                    if n // 2 < t_begin:
                        continue
                    r = rows.add(kind=KIND_SWEEP, station=st.index, lighthouse=st.channel, axis=plane, sensor=s,
                                 hw_sensor=int(hw_of[s]), tick=n >> 1, half=n & 1, angle_model=ang, angle_wire=wire,
                                 flags=flag)
                    words.append(Lh2Word(n / 2.0, order, st.channel, KIND_SWEEP, n, int(hw_of[s]), r))
                    order += 1
            k += 1
    return words


def spurious_lh2(rate_hz: float, sims, rows: HitRows, rng: np.random.Generator, t_begin: int, t_end: int,
                 n_sensors: int, hw_of: np.ndarray) -> list[Lh2Word]:
    """Random sweep words (stray light) at ``rate_hz`` on the scene's channels."""
    n = int(rng.poisson(rate_hz * (t_end - t_begin) / TICKS_PER_SECOND)) if rate_hz > 0 and sims else 0
    out = []
    for i in range(n):
        sim = sims[int(rng.integers(0, len(sims)))]
        s = int(rng.integers(0, n_sensors))
        half = int(rng.integers(2 * t_begin, 2 * t_end))
        r = rows.add(kind=KIND_SWEEP, station=sim.spec.index, lighthouse=sim.spec.channel, axis=-1, sensor=s,
                     hw_sensor=int(hw_of[s]), tick=half >> 1, half=half & 1, flags=FLAG_SPURIOUS)
        out.append(Lh2Word(half / 2.0, 10**9 + i, sim.spec.channel, KIND_SWEEP, half, int(hw_of[s]), r))
    return out
