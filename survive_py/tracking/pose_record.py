"""The record every estimator emits: one pose (or the reason there is none) of one device.

A record is not tied to any solver's result type: the per-sweep estimator and the fusion estimator
both fill it (``estimator`` says which).

Frames and units: ``T_world_device`` maps the device's ``modelPoints`` frame into the world (z up,
metres); ``timecode`` is the 64-bit device clock in 48 MHz ticks; ``covariance`` is the 6x6 of the
body-frame right-perturbation tangent ``[omega (rad), v (m)]`` (GTSAM's Pose3 convention);
``position_covariance_world`` its position block in world axes (m^2); ``velocity_world`` m/s in
world axes; ``angular_velocity_body`` rad/s in body axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from solver.se3 import Transform

#: statuses whose record carries a pose
POSE_STATUSES = frozenset({"ok", "reinitialised", "predicted", "imu_only", "filtered"})


@dataclass(frozen=True)
class PoseRecord:
    """One estimate of one device (see the module docstring).

    :param status: ``ok`` (light-supported estimate), ``reinitialised`` (valid; a fresh PnP start),
        ``filtered`` (fusion, low-latency: the newest keyframe as first estimated), ``predicted``
        (fusion, low-latency: IMU-propagated from the newest keyframe), ``imu_only`` (fusion: no light
        for longer than the light-support window, carried by the IMU), or why there is no pose
        (``lost``, ``no_usable_station``, ``not_converged``, ``no_config``...).
    :param ok: the record carries a pose (``T_world_device`` is set).
    :param message: the reason, in words, where the status is not enough.
    """

    device: str
    timecode: int
    status: str
    ok: bool
    T_world_device: Transform | None = None
    covariance: np.ndarray | None = None
    position_covariance_world: np.ndarray | None = None
    residual_rms_rad: float = float("nan")
    measurements_used: int = 0
    measurements: int = 0
    sensors_used: dict[int, int] = field(default_factory=dict)
    station_rms_rad: dict[int, float] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    skipped_stations: dict[int, str] = field(default_factory=dict)
    message: str = ""
    velocity_world: np.ndarray | None = None
    angular_velocity_body: np.ndarray | None = None
    estimator: str = "sweep"

    @staticmethod
    def failed(device: str, timecode: int, status: str, message: str = "", measurements: int = 0,
               estimator: str = "sweep") -> PoseRecord:
        return PoseRecord(device, int(timecode), status, False, measurements=measurements, message=message,
                          estimator=estimator)
