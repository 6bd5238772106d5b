import warnings

import numpy as np
import pytest
from scenes import SIGMA, two_station_scene

from solver.geometry import (
    GeometrySample,
    GeometryStatus,
    StationMovedWarning,
    WorldFrameSpec,
    _level_rotation,
    check_and_resolve_moved_stations,
    solve_station_geometry,
)
from solver.measurements import AngleMeasurements, StationModel
from solver.se3 import Transform
from solver.synthetic import accelerometer_reading, simulate_measurements

G_NOISE = 5e-4  # accelerometer noise per sample (g), i.e. ~5e-4 rad of direction


def _static_samples(P, N, st, T, rng, n):
    return [GeometrySample(simulate_measurements(P, N, T, st, SIGMA, rng), accelerometer_reading(T, G_NOISE, rng))
            for _ in range(n)]


def _unposed(st):
    return {k: StationModel(s.generation, s.calibration) for k, s in st.items()}


def _device_start_world(T_wd0):
    """T_ourworld_trueworld for the device_start convention, from the true device pose."""
    up = T_wd0.R.T @ np.array([0.0, 0.0, 1.0])
    return Transform(_level_rotation(up), np.zeros(3)) @ T_wd0.inverse()


@pytest.mark.parametrize("generation", [1, 2])
@pytest.mark.parametrize("seed", [21, 22])
def test_static_device_station_poses(generation, seed):
    P, N, st, T, rng = two_station_scene(generation, seed)
    samples = _static_samples(P, N, st, T, rng, 400)  # ~13 s of sweeps at 30 Hz
    sol = solve_station_geometry(samples, P, _unposed(st), sigma_rad=SIGMA, gravity_sigma_rad=G_NOISE,
                                 normals_device=N, static=True)
    assert sol.status == GeometryStatus.OK, sol.message
    W = _device_start_world(T)
    for k in st:
        truth = W @ st[k].T_world_station
        assert sol.T_world_station[k].distance_to(truth) < 2e-3
        assert np.degrees(sol.T_world_station[k].rotation_angle_to(truth)) < 0.05
        assert sol.residual_rms_rad[k] < 1.2 * SIGMA
        # the reported covariance is the right size for the error
        sd = np.sqrt(np.trace(sol.station_covariance[k][3:, 3:]))
        assert sol.T_world_station[k].distance_to(truth) < 4 * sd
    # device_start: the device origin is the world origin and the world z is up
    assert np.linalg.norm(sol.T_world_device[0].t) < 1e-6


def test_moving_device_bundle_adjustment():
    P, N, st, T0, rng = two_station_scene(2, 23)
    samples, poses = [], []
    for k in range(25):
        T = Transform.exp([0, 0, 0, *rng.uniform(-0.3, 0.3, 3)]) @ T0 @ Transform.exp([*rng.normal(0, 0.2, 3), 0, 0, 0])
        poses.append(T)
        samples.append(GeometrySample(simulate_measurements(P, N, T, st, SIGMA, rng),
                                      accelerometer_reading(T, G_NOISE, rng)))
    sol = solve_station_geometry(samples, P, _unposed(st), sigma_rad=SIGMA, gravity_sigma_rad=G_NOISE,
                                 normals_device=N)
    assert sol.status == GeometryStatus.OK, sol.message
    W = _device_start_world(poses[0])
    for k in st:
        truth = W @ st[k].T_world_station
        # 25 single sweeps: the world heading hangs on sample 0's orientation, so a few mm at 3 m
        assert sol.T_world_station[k].distance_to(truth) < 10e-3
        assert np.degrees(sol.T_world_station[k].rotation_angle_to(truth)) < 0.2
    # gauge-free check: the stations relative to each other
    rel_est = sol.T_world_station[0].inverse() @ sol.T_world_station[1]
    rel_true = st[0].T_world_station.inverse() @ st[1].T_world_station
    assert rel_est.distance_to(rel_true) < 10e-3
    solved = [i for i, Td in enumerate(sol.T_world_device) if Td is not None]
    assert len(solved) >= 20  # a sample may see too few sensors to be placed
    for i in solved:
        assert sol.T_world_device[i].distance_to(W @ poses[i]) < 10e-3


def test_first_station_world_frame():
    P, N, st, T, rng = two_station_scene(1, 24)
    samples = _static_samples(P, N, st, T, rng, 50)
    sol = solve_station_geometry(samples, P, _unposed(st), WorldFrameSpec("first_station", 1, 0.5),
                                 sigma_rad=SIGMA, gravity_sigma_rad=G_NOISE, static=True)
    assert sol.ok
    T1 = sol.T_world_station[1]
    np.testing.assert_allclose(T1.t, [0, 0, 0.5], atol=1e-9)
    view = T1.R @ np.array([0.0, 0.0, -1.0])
    assert abs(view[1]) < 1e-9 and view[0] > 0
    # z is still up: the device's up direction in the world matches gravity
    up_world = sol.T_world_device[0].R @ (T.R.T @ np.array([0, 0, 1.0]))
    assert np.degrees(np.arccos(up_world[2])) < 0.05


def test_without_accelerometer_world_is_device_frame():
    P, N, st, T, rng = two_station_scene(2, 25)
    samples = [GeometrySample(simulate_measurements(P, N, T, st, SIGMA, rng)) for _ in range(20)]
    sol = solve_station_geometry(samples, P, _unposed(st), sigma_rad=SIGMA, static=True)
    assert sol.status == GeometryStatus.NO_GRAVITY and not sol.gravity_used
    assert sol.T_world_device[0].distance_to(Transform.identity()) < 1e-6
    assert sol.T_world_device[0].rotation_angle_to(Transform.identity()) < 1e-6


def test_uncalibrated_station_and_nan_angles():
    P, N, st, T, rng = two_station_scene(2, 26)
    samples = _static_samples(P, N, st, T, rng, 20)
    s0 = samples[0].meas
    a = s0.angle.copy()
    a[::3] = np.nan
    samples[0] = GeometrySample(AngleMeasurements(s0.station, s0.sensor, s0.axis, a), samples[0].accel_device)
    models = _unposed(st)
    models[1] = StationModel(2, None)
    sol = solve_station_geometry(samples, P, models, sigma_rad=SIGMA, gravity_sigma_rad=G_NOISE, static=True)
    assert sol.status == GeometryStatus.PARTIAL
    assert sol.unsolved == {1: "no calibration yet"} and set(sol.T_world_station) == {0}
    # nothing usable at all
    bad = solve_station_geometry([], P, models)
    assert bad.status == GeometryStatus.TOO_FEW_MEASUREMENTS
    assert solve_station_geometry(samples, P[:, :1], models).status == GeometryStatus.INVALID_INPUT


def test_moved_station_is_detected_and_resolved_with_warning():
    P, N, st, T, rng = two_station_scene(1, 27)
    # a third station keeps the majority when one moves
    from solver.synthetic import look_at
    st = dict(st)
    st[2] = StationModel(1, st[0].calibration, look_at([-2.5, 0.5, 2.2], [0, 0, 1]))
    saved = {k: s for k, s in st.items()}
    moved_truth = Transform.exp([0, 0, 0.05, 0.10, 0.0, -0.05]) @ st[1].T_world_station
    now = dict(st)
    now[1] = StationModel(1, st[1].calibration, moved_truth)
    samples = _static_samples(P, N, now, T, rng, 30)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        poses, checks = check_and_resolve_moved_stations(samples, P, saved, sigma_rad=SIGMA, normals_device=N,
                                                         static=True)
    assert checks[1].moved and not checks[0].moved and not checks[2].moved
    assert any(issubclass(x.category, StationMovedWarning) for x in w)
    assert poses[1].distance_to(moved_truth) < 5e-3
    assert poses[0] is saved[0].T_world_station


def test_unmoved_stations_with_a_few_outliers_are_not_flagged():
    """Reflections in a real capture: 2 % of one station's angles off by up to 10 mrad.  The pair
    check is robust to them (a saved-then-loaded geometry must not 'disagree'), and still finds a
    moved station among the same outliers."""
    P, N, st, T, rng = two_station_scene(2, 31)
    samples = _static_samples(P, N, st, T, rng, 60)
    noisy = []
    for s in samples:
        m = s.meas
        ang = m.angle.copy()
        hit = (m.station == 1) & (rng.random(len(ang)) < 0.02)
        ang[hit] += rng.uniform(2e-3, 1e-2, hit.sum()) * rng.choice([-1, 1], hit.sum())
        noisy.append(GeometrySample(AngleMeasurements(m.station, m.sensor, m.axis, ang), s.accel_device))
    assert sum(int(((a.meas.angle - b.meas.angle) != 0).sum()) for a, b in zip(noisy, samples)) > 20
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        poses, checks = check_and_resolve_moved_stations(noisy, P, st, sigma_rad=SIGMA, normals_device=N, static=True)
    assert not any(c.moved for c in checks.values()), checks
    assert not [x for x in w if issubclass(x.category, StationMovedWarning)]
    assert all(checks[k].rms_rad < 2 * SIGMA for k in checks)


@pytest.mark.parametrize("generation", [1, 2])
def test_the_start_from_channel_means_reaches_the_adjustment_of_every_hit(generation, monkeypatch):
    """Stops of 30 repeated sweeps each: the initialisation on each stop's channel means (a thirtieth
    of its hits) ends, after the adjustment on every hit, where the start from every hit does."""
    P, N, st, T0, rng = two_station_scene(generation, 41)
    samples = []
    for _ in range(4):
        T = Transform.exp([0, 0, 0, *rng.uniform(-0.3, 0.3, 3)]) @ T0 @ Transform.exp([*rng.normal(0, 0.2, 3), 0, 0, 0])
        m = AngleMeasurements.concatenate([simulate_measurements(P, N, T, st, SIGMA, rng) for _ in range(30)])
        samples.append(GeometrySample(m, accelerometer_reading(T, G_NOISE, rng)))
    kw = dict(sigma_rad=SIGMA, gravity_sigma_rad=G_NOISE, normals_device=N)
    means = solve_station_geometry(samples, P, _unposed(st), **kw)
    monkeypatch.setattr(AngleMeasurements, "channel_means", lambda self: self)  # the start from every hit
    every = solve_station_geometry(samples, P, _unposed(st), **kw)
    assert means.status == every.status == GeometryStatus.OK
    for k in st:
        assert means.T_world_station[k].distance_to(every.T_world_station[k]) < 1e-8
        assert means.T_world_station[k].rotation_angle_to(every.T_world_station[k]) < 1e-8
    assert means.residual_rms_rad == pytest.approx(every.residual_rms_rad, rel=1e-9)
