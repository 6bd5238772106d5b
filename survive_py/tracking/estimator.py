"""The estimator interface: what every per-device pose estimator gets and gives.

An estimator is a plug-in (as libsurvive's posers are): one object per device, no global state,
fed the same calls by a live device and by a capture replay, in any interleaving of the two streams
(an estimator orders what it needs by time itself):

* ``on_imu(timecode, accel_g, gyro_rad_s)``: IMU samples as arrays, ``timecode`` (N,) int64 device
  ticks at 48 MHz, ``accel_g`` (N, 3) specific force in g and ``gyro_rad_s`` (N, 3) in rad/s, both in
  the IMU's own frame as the decoder gives them (``T_trackref_imu`` maps it into the body frame).
* ``on_light(sweeps, windows)``: closed sweeps (:class:`survive_py.tracking.sweep_grouping.Sweep`,
  each the hits of one station axis in one pass) and the solve windows they completed
  (:class:`survive_py.tracking.sweep_grouping.SolveWindow`); an estimator uses either or both.
  ``light_until`` (ticks, optional): every sweep that closes before it has been delivered, so a
  stretch before it without sweeps is truly dark (an IMU-driven estimator may then go on alone).
* ``finish()``: end of the stream.

Each call returns the :class:`survive_py.tracking.pose_record.PoseRecord` values it completes.
Implementations: :mod:`survive_py.tracking.sweep_estimator` (per-window PnP + robust least squares,
light only) and :mod:`survive_py.tracking.fusion_estimator` (GTSAM factor graph, light + IMU).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from survive_py.tracking.pose_record import PoseRecord
from survive_py.tracking.sweep_grouping import SolveWindow, Sweep

ESTIMATORS = ("fusion", "sweep")


class Estimator(Protocol):
    name: str

    def on_imu(self, timecode: np.ndarray, accel_g: np.ndarray, gyro_rad_s: np.ndarray,
               saturated: np.ndarray | None = None) -> list[PoseRecord]: ...
    # saturated: (N, 6) bool, the IMU's axes (accelerometer x y z, gyroscope x y z) at full scale (clipped)

    def on_light(self, sweeps: list[Sweep], windows: list[SolveWindow],
                 light_until: int | None = None) -> list[PoseRecord]: ...

    def finish(self) -> list[PoseRecord]: ...
