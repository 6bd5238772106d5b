"""IMU scaling: raw accelerometer / gyroscope counts to g and rad/s.

1. counts x range scale: from feature report 0x01 (gyro mode, acc mode), ``acc = {2,4,8,16}[m] g /
   32768`` and ``gyro = {250,500,1000,2000}[m] deg/s / 32768``; without a mode report the defaults
   are the Vive HMD's 1/8192 g and 500 deg/s, and 2/8192 g and 2000 deg/s for every other device,
   except an HMD that is not a Vive (the Index HMD, model "Utah MP"): once its configuration says so,
   modes 1/1 (4 g, 500 deg/s), what libsurvive recorded for that model (``IMU_SCALES 1 1`` in
   haagh-tracking); with the generic default its accelerometer read 2 g at rest and its gyro 4x.
2. then the configuration's per-axis ``acc_scale`` / ``gyro_scale``.

The configuration's ``acc_bias`` / ``gyro_bias`` are kept in ``DeviceConfig.imu`` but not
subtracted: their unit is undocumented (subtracting ``acc_bias`` as g moves a resting device's
|a| by up to 0.2 g on the shared captures), and libsurvive's calibrated ``I`` lines show it does not
subtract them either; the fusion estimates the biases online.  This reproduces libsurvive's ``I``
values (checked by ``tests/decoder/test_imu_scaling.py``).
"""

from __future__ import annotations

import math

import numpy as np

from decoder.config import DeviceConfig, ImuCalibration

ACC_RANGES_G = (2.0, 4.0, 8.0, 16.0)
GYRO_RANGES_DEG_S = (250.0, 500.0, 1000.0, 2000.0)
_DEG = math.pi / 180.0


def index_hmd(config: DeviceConfig) -> bool:
    """An HMD whose configuration is not a Vive's (the Index HMD: model "Utah MP")."""
    return (str(getattr(config, "device_class", "")).lower() == "hmd"
            and not str(getattr(config, "model", "")).lower().startswith("vive"))


class ImuScaler:
    """Turns raw IMU counts of one device into (accel_g, gyro_rad_s)."""

    def __init__(self, is_hmd: bool = False) -> None:
        if is_hmd:
            self.acc_per_count = 1.0 / 8192.0
            self.gyro_per_count = 500.0 / 32768.0 * _DEG
        else:
            self.acc_per_count = 2.0 / 8192.0
            self.gyro_per_count = 2000.0 / 32768.0 * _DEG
        self.cal = ImuCalibration()
        self.modes_reported = False

    def set_modes(self, gyro_mode: int, acc_mode: int) -> None:
        """Apply a feature-report 0x01 reply (mode indices 0..3; out-of-range modes are ignored)."""
        self.modes_reported = True
        self._apply(gyro_mode, acc_mode)

    def _apply(self, gyro_mode: int, acc_mode: int) -> None:
        if 0 <= acc_mode < 4:
            self.acc_per_count = ACC_RANGES_G[acc_mode] / 32768.0
        if 0 <= gyro_mode < 4:
            self.gyro_per_count = GYRO_RANGES_DEG_S[gyro_mode] / 32768.0 * _DEG

    def set_config(self, config: DeviceConfig) -> None:
        self.cal = config.imu
        if not self.modes_reported and index_hmd(config):
            self._apply(1, 1)

    def __call__(self, raw: tuple[int, ...]) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        a, g, c = self.acc_per_count, self.gyro_per_count, self.cal
        asc, gsc = c.acc_scale, c.gyro_scale
        acc = (raw[0] * a * asc[0], raw[1] * a * asc[1], raw[2] * a * asc[2])
        gyro = (raw[3] * g * gsc[0], raw[4] * g * gsc[1], raw[5] * g * gsc[2])
        return acc, gyro

    def scale_arrays(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised ``__call__``: raw (n, 6) counts to (accel_g (n, 3), gyro_rad_s (n, 3))."""
        c = self.cal
        r = raw.astype(np.float64)
        acc = r[:, :3] * (self.acc_per_count * np.asarray(c.acc_scale))
        gyro = r[:, 3:] * (self.gyro_per_count * np.asarray(c.gyro_scale))
        return acc, gyro
