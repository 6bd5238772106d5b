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


_ARRAYS = (("covariance", (6, 6)), ("position_covariance_world", (3, 3)), ("velocity_world", (3,)),
           ("angular_velocity_body", (3,)))
_SCALARS = ("device", "timecode", "status", "ok", "residual_rms_rad", "measurements_used", "measurements",
            "sensors_used", "station_rms_rad", "dropped", "skipped_stations", "message", "estimator")


def pack_records(records: list[PoseRecord]) -> tuple:
    """Records as a few arrays (poses, covariances, velocities stacked; which are set) and a list of
    their other fields: 4x cheaper to pickle and 4x cheaper to load than the records themselves
    (a second process's records on their way back: :mod:`survive_py.tracking.split_replay`)."""
    n = len(records)
    R, t = np.zeros((n, 3, 3)), np.zeros((n, 3))
    arrays = [np.zeros((n,) + shape) for _, shape in _ARRAYS]
    has = np.zeros((n, 1 + len(_ARRAYS)), bool)
    rest = []
    for i, r in enumerate(records):
        if r.T_world_device is not None:
            R[i], t[i], has[i, 0] = r.T_world_device.R, r.T_world_device.t, True
        for j, (name, _) in enumerate(_ARRAYS):
            v = getattr(r, name)
            if v is not None:
                arrays[j][i], has[i, j + 1] = v, True
        rest.append(tuple(getattr(r, k) for k in _SCALARS))
    return R, t, arrays, has, rest


def unpack_records(packed: tuple) -> list[PoseRecord]:
    """The records of :func:`pack_records` (their arrays are views into the packed ones)."""
    R, t, arrays, has, rest = packed
    cov, pcov, vel, w = arrays
    out = []
    for i, (dev, tc, st, ok, res, used, meas, su, sr, dr, sk, msg, est) in enumerate(rest):
        h = has[i]
        out.append(PoseRecord(dev, tc, st, ok, Transform(R[i], t[i]) if h[0] else None, cov[i] if h[1] else None,
                              pcov[i] if h[2] else None, res, used, meas, su, sr, dr, sk, msg,
                              vel[i] if h[3] else None, w[i] if h[4] else None, est))
    return out
