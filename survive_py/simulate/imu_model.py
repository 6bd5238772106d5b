"""The IMU: what an accelerometer and a gyroscope at the device's IMU frame read along a trajectory.

* specific force ``f = R_world_imu^T (a_imu - g)`` with ``g = (0, 0, -9.80665) m/s^2`` (z up), in
  **g**; ``a_imu = a + R (dw x r + w x (w x r))`` is the acceleration of the IMU's origin ``r``
  (trackref frame, metres) -- so a resting device reads +1 g along the world's up axis;
* angular rate ``w_imu = R_trackref_imu^T w_body`` in **rad/s**;
* noise: white, ``sigma = density * sqrt(rate)`` per sample (density in g/sqrt(Hz) and
  rad/s/sqrt(Hz)); bias: initial value plus a random walk of ``walk * sqrt(dt)`` per sample;
* counts: ``round(value / (range_per_count * config_scale))`` as int16, the inverse of
  ``decoder.imu.ImuScaler`` (accelerometer range mode 2 = +-8 g, gyro mode 3 = +-2000 deg/s: the
  modes a 2018 tracker and a Watchman report in feature report 0x01, ``01 03 02``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.se3 import Transform
from survive_py.simulate.scene import ImuSpec
from survive_py.simulate.trajectory import TrajectoryState

STANDARD_GRAVITY = 9.80665  # m/s^2
GRAVITY_WORLD = np.array([0.0, 0.0, -STANDARD_GRAVITY])
ACC_MODE = 2
GYRO_MODE = 3
ACC_PER_COUNT_G = 8.0 / 32768.0
GYRO_PER_COUNT_RAD_S = 2000.0 / 32768.0 * np.pi / 180.0


@dataclass(frozen=True)
class ImuReadings:
    """Per sample: ``acc_g`` / ``gyro_rad_s`` (N, 3) true values in the IMU frame; ``acc_meas_g`` /
    ``gyro_meas_rad_s`` with bias and noise; ``raw`` (N, 6) int counts; the biases (N, 3)."""

    acc_g: np.ndarray
    gyro_rad_s: np.ndarray
    acc_meas_g: np.ndarray
    gyro_meas_rad_s: np.ndarray
    acc_bias_g: np.ndarray
    gyro_bias_rad_s: np.ndarray
    raw: np.ndarray


def true_imu(state: TrajectoryState, T_trackref_imu: Transform) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free (specific force in g, angular rate in rad/s), IMU frame, (N, 3) each."""
    r = T_trackref_imu.t
    w, dw = state.w_body, state.dw_body
    lever = np.cross(dw, r) + np.cross(w, np.cross(w, r))
    a_imu = state.a + np.einsum("nij,nj->ni", state.R, lever)
    f_world = a_imu - GRAVITY_WORLD
    R_wi = state.R @ T_trackref_imu.R
    f_imu = np.einsum("nji,nj->ni", R_wi, f_world) / STANDARD_GRAVITY
    w_imu = w @ T_trackref_imu.R  # R_ti^T w, row form
    return f_imu, w_imu


def measure(state: TrajectoryState, T_trackref_imu: Transform, spec: ImuSpec, dt_s: float,
            rng: np.random.Generator, noise: bool, acc_scale, gyro_scale) -> ImuReadings:
    """IMU samples along ``state`` (one per row), with noise and bias when ``noise``."""
    acc, gyro = true_imu(state, T_trackref_imu)
    n = len(acc)
    if noise:
        ab = np.asarray(spec.acc_bias, float) + np.cumsum(
            rng.normal(0, spec.acc_bias_walk * np.sqrt(dt_s), (n, 3)), axis=0)
        gb = np.asarray(spec.gyro_bias, float) + np.cumsum(
            rng.normal(0, spec.gyro_bias_walk * np.sqrt(dt_s), (n, 3)), axis=0)
        an = rng.normal(0, spec.acc_noise_density / np.sqrt(dt_s), (n, 3))
        gn = rng.normal(0, spec.gyro_noise_density / np.sqrt(dt_s), (n, 3))
    else:
        ab = np.zeros((n, 3))
        gb = np.zeros((n, 3))
        an = gn = np.zeros((n, 3))
    am = acc + ab + an
    gm = gyro + gb + gn
    ra = np.rint(am / (ACC_PER_COUNT_G * np.asarray(acc_scale, float)))
    rg = np.rint(gm / (GYRO_PER_COUNT_RAD_S * np.asarray(gyro_scale, float)))
    raw = np.clip(np.concatenate([ra, rg], axis=1), -32768, 32767).astype(np.int64)
    return ImuReadings(acc, gyro, am, gm, ab, gb, raw)
