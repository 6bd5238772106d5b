"""Synthetic lighthouse scenes for tests and simulators: station placement, visibility, noisy angles.

Everything is built on the pure models (:mod:`solver.reprojection`), so a raw-capture simulator can
reuse :func:`simulate_measurements` to generate the angles its hits must encode.

World frame: z up, metres.  Poses are ``T_world_station`` / ``T_world_device``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from solver.calibration_model import CAL_FIELDS, LighthouseCalibration
from solver.measurements import AngleMeasurements, StationModel
from solver.reprojection import predict
from solver.se3 import Transform, so3_exp

ArrayF = npt.NDArray[np.float64]

#: Half field of view used for visibility (rad): LH1 sweeps +-60 deg, LH2 about +-60 deg too.
DEFAULT_HALF_FOV = np.radians(60.0)


def look_at(position_world: npt.ArrayLike, target_world: npt.ArrayLike,
            up_world: npt.ArrayLike = (0.0, 0.0, 1.0)) -> Transform:
    """``T_world_station`` of a station at ``position_world`` whose -Z axis points at ``target_world``
    and whose +Y axis is as close to ``up_world`` as possible."""
    p = np.asarray(position_world, float)
    fwd = np.asarray(target_world, float) - p
    fwd /= np.linalg.norm(fwd)
    z = -fwd
    up = np.asarray(up_world, float)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Transform(np.column_stack([x, y, z]), p)


def random_calibration(generation: int, rng: np.random.Generator, scale: float = 1.0) -> LighthouseCalibration:
    """A factory calibration with magnitudes like real stations' (LH1: tilt in tan form)."""
    if generation == 1:
        mags = {"phase": 0.05, "tilt": 0.01, "curve": 0.004, "gibphase": np.pi, "gibmag": 0.02,
                "ogeephase": 0.0, "ogeemag": 0.0}
    else:
        mags = {"phase": 0.008, "tilt": 0.05, "curve": 0.3, "gibphase": np.pi, "gibmag": 0.008,
                "ogeephase": np.pi, "ogeemag": 0.35}
    vals = {}
    for k in CAL_FIELDS:
        m = mags[k] if k in ("gibphase", "ogeephase") else mags[k] * scale
        vals[k] = rng.uniform(-m, m, 2)
    if generation == 2:  # real LH2 stations have phase[0] = 0 and opposite-signed tilts
        vals["phase"][0] = 0.0
        vals["tilt"] = np.array([-1.0, 1.0]) * np.abs(vals["tilt"])
    return LighthouseCalibration(**vals)


def place_stations(n: int, rng: np.random.Generator, target_world: npt.ArrayLike = (0.0, 0.0, 1.0),
                   distance_range: tuple[float, float] = (2.0, 4.0), height_range: tuple[float, float] = (1.8, 2.4),
                   ) -> list[Transform]:
    """``n`` stations around ``target_world`` at horizontal-ish distances in ``distance_range`` (m),
    spread in azimuth, mounted high and looking at the target (a room setup)."""
    target = np.asarray(target_world, float)
    az0 = rng.uniform(0, 2 * np.pi)
    out = []
    for i in range(n):
        az = az0 + 2 * np.pi * i / n + rng.uniform(-0.3, 0.3)
        d = rng.uniform(*distance_range)
        h = rng.uniform(*height_range)
        dz = h - target[2]
        horiz = np.sqrt(max(d * d - dz * dz, 0.25))
        pos = target + np.array([horiz * np.cos(az), horiz * np.sin(az), dz])
        T = look_at(pos, target)
        # a little roll about the viewing axis, as a mounted station has
        out.append(T @ Transform(so3_exp([0.0, 0.0, rng.uniform(-0.1, 0.1)]), np.zeros(3)))
    return out


def random_device_pose(rng: np.random.Generator, center_world: npt.ArrayLike = (0.0, 0.0, 1.0),
                       position_spread: float = 0.2) -> Transform:
    """A device pose near ``center_world`` with a random orientation."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return Transform.from_quat(q, np.asarray(center_world, float) + rng.uniform(-position_spread, position_spread, 3))


def visible_sensors(points_device: npt.ArrayLike, normals_device: npt.ArrayLike | None, T_world_device: Transform,
                    T_world_station: Transform, half_fov: float = DEFAULT_HALF_FOV,
                    min_normal_cos: float = 0.1) -> npt.NDArray[np.bool_]:
    """Mask (S,) of sensors that can see the station: in front of it, inside its field of view and,
    with normals, facing it (``cos`` between normal and direction to station >= ``min_normal_cos``)."""
    Pd = np.asarray(points_device, float)
    T_s_d = T_world_station.inverse() @ T_world_device
    Ps = T_s_d.apply(Pd)
    front = -Ps[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        in_fov = (front > 0.05) & (np.abs(np.arctan2(Ps[:, 0], front)) < half_fov) & \
                 (np.abs(np.arctan2(Ps[:, 1], front)) < half_fov)
    if normals_device is None:
        return in_fov
    # direction sensor -> station, in the device frame
    st_in_dev = T_s_d.inverse().t
    to_st = st_in_dev - Pd
    to_st /= np.linalg.norm(to_st, axis=1, keepdims=True)
    facing = np.einsum("ij,ij->i", np.asarray(normals_device, float), to_st) >= min_normal_cos
    return in_fov & facing


def simulate_measurements(points_device: npt.ArrayLike, normals_device: npt.ArrayLike | None,
                          T_world_device: Transform, stations: Mapping[int, StationModel],
                          sigma_rad: float = 0.0, rng: np.random.Generator | None = None,
                          half_fov: float = DEFAULT_HALF_FOV, min_normal_cos: float = 0.1) -> AngleMeasurements:
    """Angles every visible sensor measures on both axes of every station (rad), with Gaussian noise
    of ``sigma_rad``.  Stations need a calibration and a pose."""
    Pd = np.asarray(points_device, float)
    parts = []
    for key, st in stations.items():
        if st.calibration is None or st.T_world_station is None:
            raise ValueError(f"station {key} needs a calibration and a pose to simulate")
        vis = np.flatnonzero(visible_sensors(Pd, normals_device, T_world_device, st.T_world_station,
                                             half_fov, min_normal_cos))
        sensors = np.concatenate([vis, vis])
        axes = np.repeat([0, 1], vis.size)
        ang = predict(Pd[sensors], axes, T_world_device, st.T_world_station, st.calibration, st.generation).angles
        if sigma_rad > 0:
            if rng is None:
                raise ValueError("rng is needed for noise")
            ang = ang + rng.normal(0.0, sigma_rad, ang.shape)
        parts.append(AngleMeasurements(np.full(sensors.size, key), sensors, axes, ang))
    return AngleMeasurements.concatenate(parts)


def accelerometer_reading(T_world_device: Transform, sigma_g: float = 0.0,
                          rng: np.random.Generator | None = None) -> ArrayF:
    """Accelerometer of a device at rest (units of g, device frame): +1 g along world +z."""
    a = T_world_device.R.T @ np.array([0.0, 0.0, 1.0])
    if sigma_g > 0:
        assert rng is not None
        a = a + rng.normal(0.0, sigma_g, 3)
    return a


def device_facing(stations_world: list[Transform], position_world: npt.ArrayLike,
                  face_axis_device: npt.ArrayLike = (0.0, 0.0, 1.0), roll: float = 0.0) -> Transform:
    """``T_world_device`` at ``position_world`` whose ``face_axis_device`` (e.g. the tracker's dome
    normal, +z) points at the mean direction of the stations, rolled by ``roll`` rad about it."""
    p = np.asarray(position_world, float)
    dirs = np.array([(T.t - p) / np.linalg.norm(T.t - p) for T in stations_world])
    f = dirs.mean(axis=0)
    f /= np.linalg.norm(f)
    a = np.asarray(face_axis_device, float)
    a = a / np.linalg.norm(a)
    v = np.cross(a, f)
    s, c = np.linalg.norm(v), float(a @ f)
    R = np.eye(3) if s < 1e-12 else so3_exp(v / s * np.arctan2(s, c))
    return Transform(R @ so3_exp(a * roll), p)
