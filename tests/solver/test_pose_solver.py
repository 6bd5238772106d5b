import numpy as np
import pytest

from scenes import SIGMA, two_station_scene
from solver.crlb import bound_from_information, device_fisher_information, device_pose_crlb
from solver.measurements import AngleMeasurements, StationModel
from solver.pose_solver import PoseSolverOptions, PoseStatus, solve_pose
from solver.se3 import Transform, so3_log
from solver.synthetic import simulate_measurements

OPT = PoseSolverOptions(sigma_rad=SIGMA)


@pytest.mark.parametrize("generation", [1, 2])
def test_static_device_accuracy_and_crlb_ratio(generation):
    # per-sweep solves, each warm-started from the previous one (the first initialises by PnP); the
    # tracker that does this in the pipeline, DeviceTracker, is tested in tests/tracking/test_device_tracker.py
    P, N, st, T, rng = two_station_scene(generation, 11)
    T_prev = None
    pos, rot, nees = [], [], []
    n_sweeps = 60
    for k in range(n_sweeps):
        s = solve_pose(simulate_measurements(P, N, T, st, SIGMA, rng), P, st, T_prev, OPT, N)
        assert s.status == (PoseStatus.REINITIALISED if k == 0 else PoseStatus.OK)
        T_prev = s.T_world_device
        E = T.inverse() @ s.T_world_device  # error in the body tangent [omega, v]
        e = np.concatenate([so3_log(E.R), E.t])
        nees.append(e @ np.linalg.solve(s.covariance, e))
        pos.append(np.linalg.norm(s.T_world_device.t - T.t))
        rot.append(np.linalg.norm(e[:3]))
        assert set(s.sensors_used) == {0, 1} and s.residual_rms_rad < 2 * SIGMA
    pos_rms, rot_rms = np.sqrt(np.mean(np.square(pos))), np.sqrt(np.mean(np.square(rot)))
    bound = device_pose_crlb(simulate_measurements(P, N, T, st, 0.0), P, T, st, SIGMA)
    assert pos_rms < 1e-3  # per sweep: well under 1 mm
    # the per-sweep solver is efficient: RMS error within 30 % of the Cramer-Rao bound
    assert 0.7 < pos_rms / bound.position_rms_m < 1.3
    assert 0.7 < rot_rms / bound.orientation_rms_rad < 1.3
    # covariance is consistent: mean NEES of a 6-dof estimate ~ 6
    assert 3.5 < np.mean(nees) < 9.0


@pytest.mark.parametrize("generation", [1, 2])
def test_static_window_meets_orientation_target(generation):
    # a static device solved over 4 sweeps (~0.1 s): orientation RMS under 0.1 deg
    P, N, st, T, rng = two_station_scene(generation, 12)
    rot, pos = [], []
    for _ in range(25):
        m = AngleMeasurements.concatenate([simulate_measurements(P, N, T, st, SIGMA, rng) for _ in range(4)])
        s = solve_pose(m, P, st, T, OPT, N)
        assert s.status == PoseStatus.OK
        rot.append(s.T_world_device.rotation_angle_to(T))
        pos.append(s.T_world_device.distance_to(T))
    assert np.degrees(np.sqrt(np.mean(np.square(rot)))) < 0.1
    assert np.sqrt(np.mean(np.square(pos))) < 0.5e-3


def test_crlb_of_window_is_sum_of_information():
    P, N, st, T, _ = two_station_scene(1, 13)
    m = simulate_measurements(P, N, T, st, 0.0)
    F = device_fisher_information(m, P, T, st, SIGMA)
    b1 = bound_from_information(F)
    b4 = device_pose_crlb(AngleMeasurements.concatenate([m] * 4), P, T, st, SIGMA)
    assert b4.position_rms_m == pytest.approx(b1.position_rms_m / 2, rel=1e-9)
    assert b4.orientation_rms_rad == pytest.approx(b1.orientation_rms_rad / 2, rel=1e-9)


def test_outliers_are_rejected():
    P, N, st, T, rng = two_station_scene(2, 14)
    m = simulate_measurements(P, N, T, st, SIGMA, rng)
    a = m.angle.copy()
    bad = [0, 5, len(m) - 1]
    a[bad] += 0.01  # reflections: 10 mrad off
    s = solve_pose(AngleMeasurements(m.station, m.sensor, m.axis, a), P, st, T, OPT, N)
    assert s.ok
    assert not s.inlier_mask[bad].any() and s.dropped.get("outlier") == 3
    assert s.T_world_device.distance_to(T) < 1e-3


def test_bad_input_gives_status_never_exception():
    P, N, st, T, rng = two_station_scene(2, 16)
    m = simulate_measurements(P, N, T, st, SIGMA, rng)
    # some NaN angles: dropped and counted, pose still good
    a = m.angle.copy()
    a[:4] = np.nan
    s = solve_pose(AngleMeasurements(m.station, m.sensor, m.axis, a), P, st, T, OPT)
    assert s.ok and s.dropped["non_finite_angle"] == 4
    # all NaN
    s = solve_pose(AngleMeasurements(m.station, m.sensor, m.axis, np.full(len(m), np.nan)), P, st, T, OPT)
    assert s.status == PoseStatus.TOO_FEW_MEASUREMENTS and s.T_world_device is None
    # too few sensors
    s = solve_pose(m.select(np.arange(5)), P, st, T, OPT)
    assert s.status == PoseStatus.TOO_FEW_MEASUREMENTS
    # a station with no calibration yet: skipped with a reason, the other one carries the solve
    st_nocal = {0: StationModel(2, None, st[0].T_world_station), 1: st[1]}
    s = solve_pose(m, P, st_nocal, T, OPT)
    assert s.ok and s.skipped_stations == {0: "no calibration yet"} and set(s.sensors_used) == {1}
    # only uncalibrated / unposed / unknown stations
    s = solve_pose(m, P, {0: StationModel(2, None), 1: StationModel(2, st[1].calibration, None)}, T, OPT)
    assert s.status == PoseStatus.NO_USABLE_STATION and s.T_world_device is None
    s = solve_pose(m, P, {}, None, OPT)
    assert s.status == PoseStatus.NO_USABLE_STATION
    # sensor index out of range
    bad = AngleMeasurements(m.station, np.where(np.arange(len(m)) < 3, 999, m.sensor), m.axis, m.angle)
    s = solve_pose(bad, P, st, T, OPT)
    assert s.ok and s.dropped["bad_sensor_index"] == 3
    # malformed sensor model / initial pose
    assert solve_pose(m, P[:, :2], st, T, OPT).status == PoseStatus.INVALID_INPUT
    assert solve_pose(m, P, st, Transform(np.full((3, 3), np.nan), np.zeros(3)), OPT).status == \
        PoseStatus.INVALID_INPUT
    # no warm start and nothing to initialise from (2 sensors per station)
    few = m.select(np.isin(m.sensor, np.unique(m.sensor)[:2]))
    s = solve_pose(few, P, st, None, PoseSolverOptions(sigma_rad=SIGMA, min_measurements=4))
    assert s.status == PoseStatus.TOO_FEW_MEASUREMENTS and s.T_world_device is None


def test_single_station_pose_is_solved_with_wider_covariance():
    P, N, st, T, rng = two_station_scene(1, 17)
    m = simulate_measurements(P, N, T, st, SIGMA, rng)
    one = solve_pose(m.select(m.station == 0), P, st, None, OPT, N)
    both = solve_pose(m, P, st, None, OPT, N)
    assert one.status == PoseStatus.REINITIALISED and both.status == PoseStatus.REINITIALISED
    assert np.trace(one.covariance[3:, 3:]) > 2 * np.trace(both.covariance[3:, 3:])
    assert one.T_world_device.distance_to(T) < 0.02
