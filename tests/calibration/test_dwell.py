"""Dwell and settle detection on the bundled robot-cell capture, against the simulation's truth."""

from __future__ import annotations

import math

import numpy as np

from calibration.dwell import DwellOptions, detect_dwells, settle_index


def _ringing_m(t: np.ndarray, timing: dict) -> np.ndarray:
    """The simulated flange's ringing after arrival (survive_py.simulate.trajectory.RobotMoves)."""
    w0 = 2 * math.pi * timing["settle_hz"]
    s = timing["settle_damping"] * w0
    wd = w0 * math.sqrt(1 - timing["settle_damping"] ** 2)
    return timing["settle_amplitude_m"] * np.exp(-s * t) * (1 - np.cos(wd * t)) ** 2


def test_dwells_are_the_robot_stops(cell_tracked, cell_truth) -> None:
    tp = cell_tracked
    stops = cell_truth["stops"]
    dwells = [(float(tp.host_s[a]), float(tp.host_s[b - 1])) for a, b in detect_dwells(tp)]
    assert len(dwells) == len(stops)
    for i, ((d0, d1), st) in enumerate(zip(dwells, stops, strict=True)):
        t0, t1 = st["t_start_s"], st["t_end_s"]
        # still from the arrival (the first stop: from the start) until the robot leaves (the last
        # stop: until the capture ends)
        assert (d0 >= 0.0 if i == 0 else t0 - 0.02 <= d0 <= t0 + 0.5), (i, d0, t0)
        assert t1 - 0.15 <= d1 <= (np.inf if i == len(stops) - 1 else t1 + 0.05), (i, d1, t1)


def test_settle_margin_drops_the_ringing_and_little_more(cell_tracked, cell_truth) -> None:
    tp = cell_tracked
    timing = cell_truth["timing"]
    margins = []
    for st in cell_truth["stops"][1:]:  # the first stop is not arrived at: no ringing
        t0, t1 = st["t_start_s"], st["t_end_s"]
        idx = np.flatnonzero((tp.host_s >= t0) & (tp.host_s <= t1) & tp.ok)
        k = settle_index(tp.p[idx], tp.R[idx], DwellOptions(), np.linalg.norm(tp.velocity_world[idx], axis=1))
        margin = float(tp.host_s[idx[k]] - t0)
        margins.append(margin)
        after = np.linspace(margin, t1 - t0, 2000)
        assert _ringing_m(after, timing).max() < 0.2e-3, margin  # the flange's motion left after the margin
        assert _ringing_m(np.linspace(0, t1 - t0, 4000), timing).max() > 1e-3  # there was ringing to drop
    assert max(margins) < 1.0  # data-decided: well short of a fixed multi-second wait
    assert min(margins) > 0.2  # the first ~0.3 s ring by more than a millimetre
