import numpy as np
import pytest

from scenes import SIGMA, two_station_scene
from solver.measurements import AngleMeasurements, StationModel
from solver.pnp_init import InitStatus, initialise_from_station
from solver.synthetic import simulate_measurements


@pytest.mark.parametrize("generation", [1, 2])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_single_sweep_pair_initialises_each_station(generation, seed):
    P, N, stations, T_wd, rng = two_station_scene(generation, seed)
    m = simulate_measurements(P, N, T_wd, stations, SIGMA, rng)  # one sweep pair of each station
    for k, st in stations.items():
        r = initialise_from_station(P, m, k, st, N, sigma_rad=SIGMA)
        assert r.status == InitStatus.OK, r.message
        T = st.T_world_station @ r.T_station_device
        # one station, one sweep pair: range is the weak direction (cm level), angles are good
        assert T.distance_to(T_wd) < 0.03
        assert np.degrees(T.rotation_angle_to(T_wd)) < 1.0
        assert r.rms_rad < 3 * SIGMA


def test_reflections_do_not_break_initialisation():
    P, N, stations, T_wd, rng = two_station_scene(2, 4)
    m = simulate_measurements(P, N, T_wd, stations, SIGMA, rng)
    sel = np.flatnonzero(m.station == 0)
    angle = m.angle.copy()
    angle[sel[:2]] += 0.03  # two reflected hits
    m = AngleMeasurements(m.station, m.sensor, m.axis, angle)
    r = initialise_from_station(P, m, 0, stations[0], N, sigma_rad=SIGMA)
    assert r.ok
    T = stations[0].T_world_station @ r.T_station_device
    assert T.distance_to(T_wd) < 0.03


def test_three_sensors_give_candidates_including_truth():
    P, N, stations, T_wd, rng = two_station_scene(1, 5)
    m = simulate_measurements(P, N, T_wd, stations, 0.0)
    seen = np.unique(m.sensor[m.station == 0])[:3]
    m3 = m.select((m.station == 0) & np.isin(m.sensor, seen))
    r = initialise_from_station(P, m3, 0, stations[0], N, sigma_rad=SIGMA, min_sensors=3)
    assert r.status in (InitStatus.OK, InitStatus.AMBIGUOUS)
    T_sd_true = stations[0].T_world_station.inverse() @ T_wd
    assert min(c.T_station_device.distance_to(T_sd_true) for c in r.candidates) < 1e-3


def test_bad_input_statuses():
    P, N, stations, T_wd, rng = two_station_scene(2, 6)
    m = simulate_measurements(P, N, T_wd, stations, SIGMA, rng)
    # too few sensors
    two = np.unique(m.sensor[m.station == 0])[:2]
    r = initialise_from_station(P, m.select((m.station == 0) & np.isin(m.sensor, two)), 0, stations[0])
    assert r.status == InitStatus.TOO_FEW_SENSORS and r.T_station_device is None
    # no calibration yet
    r = initialise_from_station(P, m, 0, StationModel(2, None))
    assert r.status == InitStatus.NO_CALIBRATION and r.T_station_device is None
    # every angle NaN
    nan = AngleMeasurements(m.station, m.sensor, m.axis, np.full(len(m), np.nan))
    r = initialise_from_station(P, nan, 0, stations[0])
    assert r.status == InitStatus.TOO_FEW_SENSORS
    # malformed sensor model
    r = initialise_from_station(P[:, :2], m, 0, stations[0])
    assert r.status == InitStatus.INVALID_INPUT
    # a station that is not in the measurements
    r = initialise_from_station(P, m, 99, stations[0])
    assert r.status == InitStatus.TOO_FEW_SENSORS
