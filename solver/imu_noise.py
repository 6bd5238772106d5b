"""The IMU's noise model and GTSAM's preintegration parameters built from it.

Units: accelerometer white noise in m/s^2/sqrt(Hz), gyroscope white noise in rad/s/sqrt(Hz), bias
random walks in m/s^3/sqrt(Hz) and rad/s^2/sqrt(Hz), initial bias sigmas in m/s^2 and rad/s.  The
world is z up with gravity ``(0, 0, -9.80665)`` m/s^2 (``PreintegrationCombinedParams.MakeSharedU``);
measurements are given to GTSAM in the IMU's own frame, and ``body_P_sensor`` is the configuration's
``T_trackref_imu`` (the IMU's pose in the ``modelPoints`` body frame).

The defaults are deliberately a little wider than the consumer-grade MEMS parts in Vive / Index
devices (BMI055 / BMI160 / ICM-20602 class: ~1.5e-3 m/s^2/sqrt(Hz) and ~1.5e-4 rad/s/sqrt(Hz) in
their data sheets) so that vibration and quantisation are covered; :func:`estimate_noise` measures
the white noise of a still stretch so that a capture can state its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import numpy.typing as npt

from solver.imu_integrals import TICKS_PER_SECOND
from solver.sweep_factor import GRAVITY_M_S2


@dataclass(frozen=True)
class ImuNoise:
    accel_noise_density: float = 4e-3  # m/s^2/sqrt(Hz)
    gyro_noise_density: float = 5e-4  # rad/s/sqrt(Hz)
    accel_bias_walk: float = 2e-3  # m/s^3/sqrt(Hz)
    gyro_bias_walk: float = 2e-4  # rad/s^2/sqrt(Hz)
    accel_bias_sigma: float = 0.3  # m/s^2, prior on the initial bias
    gyro_bias_sigma: float = 0.02  # rad/s
    integration_sigma: float = 1e-4  # m/s per sqrt(s): the integration (position from velocity) error

    def __post_init__(self) -> None:
        for name, v in self.__dict__.items():
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"ImuNoise.{name} must be positive and finite, got {v!r}")


def preintegration_params(noise: ImuNoise, T_body_imu: npt.ArrayLike) -> gtsam.PreintegrationCombinedParams:
    """GTSAM's combined-IMU parameters for ``noise`` with the IMU at ``T_body_imu`` (4x4)."""
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(GRAVITY_M_S2)
    I3 = np.eye(3)
    p.setAccelerometerCovariance(I3 * noise.accel_noise_density ** 2)
    p.setGyroscopeCovariance(I3 * noise.gyro_noise_density ** 2)
    p.setIntegrationCovariance(I3 * noise.integration_sigma ** 2)
    p.setBiasAccCovariance(I3 * noise.accel_bias_walk ** 2)
    p.setBiasOmegaCovariance(I3 * noise.gyro_bias_walk ** 2)
    p.setBodyPSensor(gtsam.Pose3(np.asarray(T_body_imu, float)))
    return p


def estimate_noise(timecode: npt.ArrayLike, accel_m_s2: npt.ArrayLike, gyro_rad_s: npt.ArrayLike
                   ) -> tuple[float, float]:
    """White-noise densities (accel m/s^2/sqrt(Hz), gyro rad/s/sqrt(Hz)) of a still stretch: the
    standard deviation of first differences / sqrt(2), times sqrt(sample period)."""
    tc = np.asarray(timecode, np.int64)
    a = np.asarray(accel_m_s2, float).reshape(-1, 3)
    g = np.asarray(gyro_rad_s, float).reshape(-1, 3)
    if len(tc) < 10:
        raise ValueError("estimate_noise needs at least 10 samples")
    period = float(np.median(np.diff(tc))) / TICKS_PER_SECOND
    sa = float(np.sqrt(np.mean(np.var(np.diff(a, axis=0), axis=0)) / 2))
    sg = float(np.sqrt(np.mean(np.var(np.diff(g, axis=0), axis=0)) / 2))
    return sa * np.sqrt(period), sg * np.sqrt(period)
