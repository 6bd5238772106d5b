"""Capture statistics for comparing simulated captures with real ones: rates, hits per sweep and
pulse lengths, computed from the decoded events of any capture (``survive_py.pipeline``) --
the numbers ``survive-py info`` counts, per second and per sweep.

* ``imu_hz``: IMU samples per second of device time;
* ``syncs_hz``: LH1 sync windows seen per second per station (any sensor), LH2 sync words per
  second per channel;
* ``hits_per_sweep``: angles per (station, axis, sweep) -- LH1 sweep = one 400k window, LH2 one
  plane of one rotor turn -- median and 10/90 percentiles;
* ``sweep_pulse_ticks`` (LH1): length of the decoded sweep hits' pulses, percentiles;
* ``sync_pulse_excess_ticks`` (LH1): sync pulse length minus its acode's nominal length.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from decoder.timecode import TICKS_PER_SECOND
from survive_py.pipeline import open_capture


def _pct(a) -> dict[str, float]:
    a = np.asarray(a, float)
    if not a.size:
        return {}
    return {"p10": float(np.percentile(a, 10)), "median": float(np.median(a)), "p90": float(np.percentile(a, 90))}


def capture_stats(path, device: str | None = None, max_seconds: float | None = None) -> dict:
    cap = open_capture(path)
    imu, angles, syncs, pulses = [], [], [], []
    t_first = None
    for ev in cap.events():
        if device is not None and getattr(ev, "device", None) != device:
            continue
        tc = getattr(ev, "timecode", None)
        if tc is not None and tc >= 0:
            if t_first is None:
                t_first = tc
            if max_seconds is not None and tc - t_first > max_seconds * TICKS_PER_SECOND:
                break
        k = ev.kind
        if k == "imu":
            imu.append(ev.timecode)
        elif k == "angle":
            angles.append(ev)
        elif k == "sync":
            syncs.append(ev)
        elif k == "pulse":
            pulses.append(ev)
    out: dict = {}
    if len(imu) > 1:
        out["imu_hz"] = (len(imu) - 1) / ((imu[-1] - imu[0]) / TICKS_PER_SECOND)
    if not angles:
        return out
    gen = angles[0].gen
    span = (angles[-1].timecode - angles[0].timecode) / TICKS_PER_SECOND
    # a sweep = the angles of one (station, axis) closer than 200k ticks to each other
    sizes = []
    for key in sorted({(a.lighthouse, a.axis) for a in angles}):
        t = np.sort([a.timecode for a in angles if (a.lighthouse, a.axis) == key])
        breaks = np.flatnonzero(np.diff(t) > 200_000)
        sizes += np.diff(np.concatenate([[0], breaks + 1, [len(t)]])).tolist()
    if gen == 1:
        out["sweep_pulse_ticks"] = _pct([a.length for a in angles])
        long = [p.length for p in pulses if 2550 <= p.length < 6550]
        exc = [ln - (2750 + 500 * ((ln - 2550) // 500)) for ln in long]
        out["sync_pulse_excess_ticks"] = _pct(exc)
        windows = Counter((p.timecode // 400_000) for p in pulses if 2550 <= p.length < 6550)
        out["syncs_hz"] = len(windows) / span if span > 0 else 0.0
    else:
        chans = Counter(s.channel for s in syncs)
        out["syncs_hz"] = {int(c): n / span for c, n in chans.items()} if span > 0 else {}
    out["hits_per_sweep"] = _pct(sizes)
    out["angles"] = len(angles)
    out["generation"] = gen
    return out
