"""DeviceTracker on synthetic solve windows: warm start, retry from PnP after a jump, the warm start
dropped after ``max_failures`` failed windows, still averaging, motion compensation.

Scenes are tests/solver's (real VIVE Tracker Pro layout, real factory calibrations, two stations
2-4 m away, 65 urad angle noise).  Windows are built from :func:`solver.synthetic.simulate_measurements`
directly: either one simulated set of angles per window, its (station, axis) sweeps a fixed spacing
apart, or a rolling sweep schedule (LH1 order x0 y0 x1 y1, a window after each station's y sweep
holding the latest sweep of every (station, axis), so consecutive windows share two of their four
sweeps, as the sweep grouper's do).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.measurements import AngleMeasurements, StationModel
from solver.pose_solver import PoseSolverOptions, PoseStatus, solve_pose
from solver.se3 import Transform, so3_exp
from solver.synthetic import device_facing, place_stations, simulate_measurements
from survive_py.tracking.device_tracker import DeviceTracker
from survive_py.tracking.sweep_grouping import TICKS_PER_SECOND, SolveWindow
from tests.solver.conftest import load_layout, real_calibrations

SIGMA = 65e-6  # rad, as tests/solver/scenes.py
OPT = PoseSolverOptions(sigma_rad=SIGMA)
SPACING = {1: 400_000, 2: 240_000}  # ticks between consecutive sweeps (LH1: 8.3 ms; LH2: 5 ms)
KEYS = [(0, 0), (0, 1), (1, 0), (1, 1)]  # (station, axis) in schedule order
T0 = 10 ** 9  # ticks of the first sweep


def two_station_scene(generation: int, seed: int):
    """tests/solver/scenes.py's scene (same rng use, so the same scene for a seed): (points, normals,
    stations {0, 1}, T_world_device facing them, rng).  (scenes.py itself is not imported: it imports
    tests/solver's conftest by the bare name ``conftest``, which under tests/tracking is this directory's.)"""
    rng = np.random.default_rng(seed)
    P, N = load_layout("vive_tracker_pro_sensors.json")
    cals = real_calibrations(generation)
    Ts = place_stations(2, rng)
    stations = {i: StationModel(generation, cals[i], Ts[i]) for i in range(2)}
    T = device_facing(Ts, [0.0, 0.0, 1.0], roll=rng.uniform(0, 2 * np.pi))
    return P, N, stations, T, rng


def window(meas: AngleMeasurements, generation: int, k: int) -> SolveWindow:
    """Window ``k`` of one set of angles: one window per cycle of four sweeps, each (station, axis)
    sweep's hits at its schedule slot, the last sweep at the reference time."""
    tc = T0 + k * 4 * SPACING[generation]
    slot = np.array([KEYS.index((int(s), int(a))) for s, a in zip(meas.station, meas.axis)], np.int64)
    hit = tc - (len(KEYS) - 1 - slot) * SPACING[generation]
    return SolveWindow("T", generation, tc, meas, hit.astype(np.int64), 1)


def rolling_windows(P, N, pose_at, stations, generation: int, n_windows: int, rng) -> list[SolveWindow]:
    """Windows of a rolling sweep schedule (see the module docstring); sweep ``j`` is simulated at
    ``pose_at(T0 + j * spacing)`` and all its hits carry that time."""
    latest: dict[tuple[int, int], tuple[AngleMeasurements, int]] = {}
    out: list[SolveWindow] = []
    j = 0
    while len(out) < n_windows:
        key, t = KEYS[j % 4], T0 + j * SPACING[generation]
        m = simulate_measurements(P, N, pose_at(t), stations, SIGMA, rng)
        latest[key] = (m.select((m.station == key[0]) & (m.axis == key[1])), t)
        if key[1] == 1 and len(latest) == 4:
            parts = [latest[q] for q in KEYS]
            meas = AngleMeasurements.concatenate([p for p, _ in parts])
            hit = np.concatenate([np.full(len(p), tp, np.int64) for p, tp in parts])
            out.append(SolveWindow("T", generation, t, meas, hit, key[0]))
        j += 1
    return out


def rms(v) -> np.ndarray:
    return np.sqrt(np.mean(np.square(v), axis=0))


@pytest.mark.parametrize("generation", [1, 2])
@pytest.mark.parametrize("full", [False, True], ids=["plain", "motion+still"])
def test_warm_start_from_the_last_good_pose(generation, full):
    # the first window initialises by PnP, every later one solves from the last good pose
    P, N, st, T, rng = two_station_scene(generation, 11)
    tr = DeviceTracker(P, N, st, OPT, motion_compensation=full, static_averaging=full)
    assert tr.last_good is None
    for k in range(10):
        s = tr.update(window(simulate_measurements(P, N, T, st, SIGMA, rng), generation, k))
        if k == 0:
            assert s.status == PoseStatus.REINITIALISED and s.initialised_from is not None
        else:
            assert s.status == PoseStatus.OK and s.initialised_from is None
        assert s.T_world_device.distance_to(T) < 1e-3 and set(s.sensors_used) == {0, 1}
        assert tr.last_good is s.T_world_device and tr.failures == 0


@pytest.mark.parametrize("generation,seed", [(1, 19), (2, 17)])
def test_retries_from_pnp_when_the_warm_start_fails(generation, seed):
    P, N, st, T, rng = two_station_scene(generation, seed)
    m1 = simulate_measurements(P, N, T, st, SIGMA, rng)
    # the device turned half around while unseen: the warm start cannot be trusted
    T2 = T @ Transform.exp([0.0, 0.0, np.pi - 0.1, 0.0, 0.0, 0.0])
    m2 = simulate_measurements(P, N, T2, st, SIGMA, rng)
    assert not solve_pose(m2, P, st, T, OPT, N).ok  # (these scenes: a solve from the old pose fails)
    tr = DeviceTracker(P, N, st, OPT)
    assert tr.update(window(m1, generation, 0)).ok
    s = tr.update(window(m2, generation, 1))  # retried from PnP in the same call
    assert s.status == PoseStatus.REINITIALISED and s.T_world_device.distance_to(T2) < 2e-3
    assert tr.last_good is s.T_world_device and tr.failures == 0


@pytest.mark.parametrize("generation", [1, 2])
def test_recovers_after_loss_by_reinitialising(generation):
    P, N, st, T, rng = two_station_scene(generation, 15)
    tr = DeviceTracker(P, N, st, OPT, max_failures=3)
    k = 0

    def update(meas):
        nonlocal k
        k += 1
        return tr.update(window(meas, generation, k))

    assert update(simulate_measurements(P, N, T, st, SIGMA, rng)).ok
    # occluded for 2 windows (< max_failures): the warm start is kept and used
    for _ in range(2):
        assert update(AngleMeasurements.empty()).status == PoseStatus.TOO_FEW_MEASUREMENTS
    assert tr.failures == 2 and tr.last_good is not None
    s = update(simulate_measurements(P, N, T, st, SIGMA, rng))
    assert s.status == PoseStatus.OK and s.T_world_device.distance_to(T) < 2e-3 and tr.failures == 0
    # occluded for 3 windows: the tracker drops its warm start, then initialises afresh
    for i in range(3):
        assert update(AngleMeasurements.empty()).status == PoseStatus.TOO_FEW_MEASUREMENTS
        assert (tr.last_good is None) == (i == 2)
    s = update(simulate_measurements(P, N, T, st, SIGMA, rng))
    assert s.status == PoseStatus.REINITIALISED and s.T_world_device.distance_to(T) < 2e-3


@pytest.mark.parametrize("generation", [1, 2])
def test_still_averaging_beats_per_window_solves(generation):
    # a static device, 32 rolling windows: the tracker solves the still run's angles as one pose
    P, N, st, T, rng = two_station_scene(generation, 21)
    ws = rolling_windows(P, N, lambda t: T, st, generation, 32, rng)
    tr = DeviceTracker(P, N, st, OPT)
    e_avg, e_win = [], []
    T_prev = None
    for w in ws:
        s = tr.update(w)
        assert s.ok
        e_avg.append((s.T_world_device.distance_to(T), s.T_world_device.rotation_angle_to(T)))
        p = solve_pose(w.meas, P, st, T_prev, OPT, N)  # the per-window solve, warm-started
        assert p.ok
        T_prev = p.T_world_device
        e_win.append((p.T_world_device.distance_to(T), p.T_world_device.rotation_angle_to(T)))
    assert tr.averaged >= len(ws) - 3 and s.message == f"still: {tr.static_windows} windows"
    # over the second half (16-30 windows averaged): well under the per-window error
    avg, win = rms(e_avg[16:]), rms(e_win[16:])
    assert avg[0] < 0.6 * win[0] and avg[1] < 0.6 * win[1], (avg, win)
    assert avg[0] < 0.2e-3


@pytest.mark.parametrize("generation", [1, 2])
def test_motion_compensation_beats_an_uncompensated_solve(generation):
    # constant velocity (0.11 m/s) and angular rate (0.2 rad/s): a window's sweeps see the device up
    # to 2.8 mm (LH1) apart, which an uncompensated solve averages into a pose that lags
    P, N, st, T, rng = two_station_scene(generation, 1)
    v, omega = np.array([0.1, -0.05, 0.0]), np.array([0.0, 0.0, 0.2])  # world frame

    def pose_at(tc: int) -> Transform:
        t = (tc - T0) / TICKS_PER_SECOND
        return Transform(so3_exp(omega * t) @ T.R, T.t + v * t)

    ws = rolling_windows(P, N, pose_at, st, generation, 40, rng)
    tr = DeviceTracker(P, N, st, OPT, static_averaging=False)
    e_comp, e_plain = [], []
    for w in ws:
        s = tr.update(w)
        assert s.ok
        truth = pose_at(w.timecode)  # the pose at the window's reference time (its newest hit)
        e_comp.append((s.T_world_device.distance_to(truth), s.T_world_device.rotation_angle_to(truth)))
        p = solve_pose(w.meas, P, st, truth, OPT, N)  # uncompensated, even warm-started at the truth
        assert p.ok  # not a failure: a biased pose with plausible residuals
        e_plain.append((p.T_world_device.distance_to(truth), p.T_world_device.rotation_angle_to(truth)))
    assert tr.twist is not None and tr.compensated >= len(ws) - 6
    # after the twist is established (4 poses over >= 20 ms, then a few more to settle it)
    comp, plain = rms(e_comp[8:]), rms(e_plain[8:])
    assert comp[0] < 0.5 * plain[0] and comp[1] < plain[1], (comp, plain)
    assert comp[0] < 0.5e-3
    # the fitted twist is the true one, in the newest pose's body axes
    R = tr.last_good.R
    assert np.linalg.norm(tr.twist[3:] - R.T @ v) < 0.02 and np.linalg.norm(tr.twist[:3] - R.T @ omega) < 0.1
