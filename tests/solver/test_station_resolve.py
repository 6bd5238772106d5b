"""One station's pose from hits at known sensor positions (``solver.station_resolve``)."""

from __future__ import annotations

import numpy as np

from solver.calibration_model import calibration_from_dict
from solver.reprojection import predict
from solver.se3 import Transform, so3_exp
from solver.station_resolve import resolve_station, station_residuals

CAL = calibration_from_dict({"phase": [0.0, -0.004], "tilt": [-0.05, 0.045], "curve": [0.29, 0.16],
                             "gibphase": [1.9, 1.7], "gibmag": [-0.007, -0.004], "ogeephase": [0.9, 2.2],
                             "ogeemag": [-0.095, -0.11]}, generation=2, tilt_form="model")


def _scene(n: int, noise: float, seed: int = 1):
    rng = np.random.default_rng(seed)
    R = so3_exp(np.array([0.9, 0.2, -0.3]))
    T_true = Transform(R, np.array([2.2, 1.6, 2.3]))
    # sensors 2-4 m in front of the station (its -Z), spread over a device-sized cloud and a few poses
    ps = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.5, 0.5, n), -rng.uniform(2.0, 4.0, n)])
    pw = T_true.apply(ps)
    axis = rng.integers(0, 2, n)
    ang = predict(pw, axis, Transform.identity(), T_true, CAL, 2).angles + rng.normal(0, noise, n)
    return T_true, pw, axis, ang


def test_a_bumped_station_is_recovered_from_its_old_pose():
    T_true, pw, axis, ang = _scene(400, 0.0)
    T_old = Transform(so3_exp(np.radians(1.5) * np.array([0, 0, 1.0])) @ T_true.R, T_true.t + [0.0, -0.04, 0.0])
    res = resolve_station(pw, axis, ang, T_old, CAL, 2)
    assert res.ok, res.message
    assert res.T_world_station.distance_to(T_true) < 1e-6
    assert res.T_world_station.rotation_angle_to(T_true) < 1e-7
    assert res.rms_rad < 1e-8 and res.hits_used == 400


def test_noise_gives_the_noise_back_and_a_covariance_that_covers_the_error():
    T_true, pw, axis, ang = _scene(600, 1e-4, seed=3)
    T_old = Transform(T_true.R, T_true.t + [0.03, 0.0, 0.01])
    res = resolve_station(pw, axis, ang, T_old, CAL, 2, sigma_rad=1e-4)
    assert res.ok
    assert 0.8e-4 < res.rms_rad < 1.2e-4, res.rms_rad
    assert res.T_world_station.distance_to(T_true) < 5 * res.position_sigma_m(), (
        res.T_world_station.distance_to(T_true), res.position_sigma_m())
    r = station_residuals(pw, axis, ang, res.T_world_station, CAL, 2)
    assert np.sqrt(np.mean(r * r)) == np.float64(res.rms_rad) or abs(np.sqrt(np.mean(r * r)) - res.rms_rad) < 1e-9


def test_gross_outliers_are_dropped():
    T_true, pw, axis, ang = _scene(300, 5e-5, seed=4)
    ang = ang.copy()
    ang[:15] += 0.02  # reflections
    res = resolve_station(pw, axis, ang, Transform(T_true.R, T_true.t + [0, 0.02, 0]), CAL, 2)
    assert res.ok and res.hits_used <= 285
    assert res.T_world_station.distance_to(T_true) < 1e-3


def test_too_few_hits_or_one_axis_is_a_message_not_an_exception():
    T_true, pw, axis, ang = _scene(40, 0.0)
    res = resolve_station(pw[:5], axis[:5], ang[:5], T_true, CAL, 2)
    assert not res.ok and "usable hits" in res.message
    res = resolve_station(pw, np.zeros(40, int), ang, T_true, CAL, 2)
    assert not res.ok and "both axes" in res.message
    res = resolve_station(pw, axis[:3], ang, T_true, CAL, 2)
    assert not res.ok and "length" in res.message
