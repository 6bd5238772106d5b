"""Synthetic test scenes on real sensor layouts and real factory calibrations (helpers for tests)."""

from __future__ import annotations

import numpy as np

from conftest import load_layout, real_calibrations
from solver.measurements import StationModel
from solver.synthetic import device_facing, place_stations

SIGMA = 65e-6  # rad, Alan Yates' "bad day" repeatability


def two_station_scene(generation: int, seed: int, layout: str = "vive_tracker_pro_sensors.json"):
    """(points, normals, stations {0, 1} with truth poses, T_world_device facing the stations, rng)."""
    rng = np.random.default_rng(seed)
    P, N = load_layout(layout)
    cals = real_calibrations(generation)
    Ts = place_stations(2, rng)
    stations = {i: StationModel(generation, cals[i], Ts[i]) for i in range(2)}
    T_wd = device_facing(Ts, [0.0, 0.0, 1.0], roll=rng.uniform(0, 2 * np.pi))
    return P, N, stations, T_wd, rng
