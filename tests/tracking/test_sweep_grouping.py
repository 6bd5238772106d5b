"""Sweep grouping: hand-made LH1 / LH2 angle schedules -> solve windows (which sweeps, when, stale)."""

from __future__ import annotations

import math

import numpy as np

from decoder.events import SweepAngle
from survive_py.tracking.sweep_grouping import (LH1_WINDOW_TICKS, GroupingOptions, SweepGrouper,
                                                default_window_ticks)

SWEEP = 400_000  # LH1: one sweep slot, 8.33 ms


def _sweep(dev, gen, lh, axis, t0, sensors=(0, 1, 2, 3), angle=0.1):
    return [SweepAngle(dev, gen, lh, s, axis, t0 + 2000 * i, angle + 0.001 * s) for i, s in enumerate(sensors)]


def _lh1_cycles(n, t0=10_000_000, stations=(0, 1)):
    """Two-station LH1 schedule: station 0 x, 0 y, 1 x, 1 y, each 8.33 ms apart."""
    evs = []
    for c in range(n):
        base = t0 + c * 4 * SWEEP
        for j, (lh, ax) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
            if lh in stations:
                evs += _sweep("T20", 1, lh, ax, base + j * SWEEP + 100_000)
    return evs


def _run(g, evs):
    out = []
    for e in evs:
        out += g.push(e)
    return out + g.flush()


def test_lh1_one_window_per_station_pass_with_both_stations():
    g = SweepGrouper("T20")
    ws = _run(g, _lh1_cycles(5))
    assert g.window_ticks == LH1_WINDOW_TICKS
    assert len(ws) == 10  # one per station pass (x then y)
    assert [w.trigger for w in ws] == [0, 1] * 5
    # from the second pass on, every window holds the latest x and y sweep of both stations
    for w in ws[1:]:
        assert sorted(set(zip(w.meas.station.tolist(), w.meas.axis.tolist()))) == [(0, 0), (0, 1), (1, 0), (1, 1)]
        assert len(w.meas) == 16
        assert w.timecode == int(w.hit_timecode.max())
        assert np.all(w.dt_s() <= 0) and w.dt_s().min() > -LH1_WINDOW_TICKS / 48e6
    # windows are ordered in time and one pass apart
    tcs = np.array([w.timecode for w in ws])
    assert np.all(np.diff(tcs) > 0)


def test_stale_sweeps_are_left_out():
    """Station 1 disappears after two cycles: later windows carry station 0 only."""
    evs = _lh1_cycles(2) + _lh1_cycles(3, t0=10_000_000 + 2 * 4 * SWEEP, stations=(0,))
    g = SweepGrouper("T20")
    ws = _run(g, evs)
    last = ws[-1]
    assert last.meas.stations() == [0]
    assert all(w.meas.stations() == [0] for w in ws[-2:])  # one cycle after it vanished


def test_lh2_window_per_rotor_turn_and_channels():
    period = 959_000
    evs = []
    for k in range(6):
        base = 5_000_000 + k * period
        evs += _sweep("T20", 2, 0, 0, base + 100_000)
        evs += _sweep("T20", 2, 0, 1, base + 420_000)
        evs += _sweep("T20", 2, 5, 0, base + 250_000)
        evs += _sweep("T20", 2, 5, 1, base + 600_000)
    evs.sort(key=lambda e: e.timecode)
    g = SweepGrouper("T20")
    ws = _run(g, evs)
    assert g.window_ticks == default_window_ticks(2)
    assert len(ws) == 12  # one per channel per rotor turn
    assert all(len(set(w.meas.station.tolist())) == 2 for w in ws[1:])
    # each window's sweeps lie within one rotor turn (+5 %) of its newest hit
    for w in ws:
        assert (w.timecode - w.hit_timecode.min()) <= default_window_ticks(2) + 10_000


def test_bad_events_do_not_crash_and_nan_angles_pass_to_the_solver():
    g = SweepGrouper("T20", GroupingOptions(window_ticks=2 * SWEEP))
    evs = _lh1_cycles(2)
    evs[3] = evs[3]._replace(angle=math.nan)
    other = SweepAngle("WM0", 1, 0, 0, 0, evs[0].timecode, 0.0)
    wrong_gen = SweepAngle("T20", 7, 0, 0, 0, evs[0].timecode, 0.0)
    ws = _run(g, [other, wrong_gen] + evs)
    assert g.rejected == 2
    assert any(np.isnan(w.meas.angle).any() for w in ws)


def test_lh1_pairs_x_with_the_following_y_when_the_stream_starts_between_them():
    """A stream starting with station 1's y sweep: its x 25 ms later must not pair with that y (the
    windows of station 1 would then always span a whole cycle); it pairs with the next y."""
    evs = _lh1_cycles(4)
    evs = [e for e in evs if e.timecode >= 10_000_000 + 3 * SWEEP]  # starts at station 1 y
    ws = _run(SweepGrouper("T20"), evs)
    assert ws and all(w.meas.axis[w.meas.station == w.trigger].tolist().count(1) > 0 for w in ws)
    for w in ws:
        k = w.meas.station == w.trigger
        x = w.hit_timecode[k & (w.meas.axis == 0)]
        y = w.hit_timecode[k & (w.meas.axis == 1)]
        assert y.min() > x.max() and y.min() - x.max() < 1.5 * SWEEP, (w.trigger, x, y)
    assert [w.trigger for w in ws] == [0, 1] * 3
