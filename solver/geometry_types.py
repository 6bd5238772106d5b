"""Station geometry's data types and shared rules: the samples, the solution, the world frame
(:class:`WorldFrameSpec`, the level rotation from the accelerometer's up) and the angle residuals
of a device pose.  The solver is :mod:`solver.geometry_solve`, its bundle adjustment
:mod:`solver.geometry_bundle`, the moved-station check :mod:`solver.station_check`; all of them
are importable from :mod:`solver.geometry`."""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from solver.measurements import AngleMeasurements, StationModel
from solver.pose_refine import wrap_angle
from solver.reprojection import predict
from solver.se3 import Transform

ArrayF = npt.NDArray[np.float64]


class StationMovedWarning(UserWarning):
    """A base station no longer fits its saved pose and was re-solved."""


class GeometryStatus(enum.Enum):
    OK = "ok"
    NO_GRAVITY = "no_gravity"  # solved, but world z = device z of sample 0 (no accelerometer data)
    PARTIAL = "partial"  # some stations could not be solved (see ``unsolved``)
    HIGH_RESIDUAL = "high_residual"
    NOT_CONVERGED = "not_converged"
    TOO_FEW_MEASUREMENTS = "too_few_measurements"
    INVALID_INPUT = "invalid_input"

    @property
    def ok(self) -> bool:
        return self in (GeometryStatus.OK, GeometryStatus.NO_GRAVITY)


@dataclass(frozen=True)
class WorldFrameSpec:
    origin: Literal["device_start", "first_station"] = "device_start"
    reference_station: int | None = None
    height_offset_m: float = 0.0


@dataclass(frozen=True)
class GeometrySample:
    """Angles seen at one device pose; ``accel_device`` = mean accelerometer at rest (device frame,
    any unit, only the direction is used: it points **up**), or None."""

    meas: AngleMeasurements
    accel_device: ArrayF | None = None


@dataclass(frozen=True)
class GeometrySolution:
    status: GeometryStatus
    T_world_station: dict[int, Transform] = field(default_factory=dict)
    station_covariance: dict[int, ArrayF] = field(default_factory=dict)  # 6x6 tangent [omega, v], right pert.
    T_world_device: list[Transform | None] = field(default_factory=list)  # per input sample (static: one)
    residual_rms_rad: dict[int, float] = field(default_factory=dict)
    measurements_used: dict[int, int] = field(default_factory=dict)
    unsolved: dict[int, str] = field(default_factory=dict)
    world: WorldFrameSpec = WorldFrameSpec()
    gravity_used: bool = False
    outliers: int = 0
    message: str = ""
    accel_bias_device: ArrayF | None = None  # the accelerometer bias solved with the stops (device frame, g), or None
    accel_bias_covariance: ArrayF | None = None  # its 3x3 covariance (g^2), from the adjustment's normal equations

    @property
    def ok(self) -> bool:
        return self.status.ok

    @property
    def accel_bias_chi2(self) -> float | None:
        """The solved bias's squared Mahalanobis distance from zero (3 dof), or None when not solved."""
        b, C = self.accel_bias_device, self.accel_bias_covariance
        if b is None or C is None:
            return None
        try:
            return float(b @ np.linalg.solve(C, b))
        except np.linalg.LinAlgError:
            return None


def _up_from_accel(a: npt.ArrayLike | None) -> ArrayF | None:
    if a is None:
        return None
    v = np.asarray(a, float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-6:
        return None
    return v / np.linalg.norm(v)


def _heading_axis(up_d: ArrayF) -> ArrayF:
    ex = np.array([1.0, 0.0, 0.0])
    return ex if abs(ex @ up_d) < np.cos(np.radians(10)) else np.array([0.0, 1.0, 0.0])


def _level_rotation(up_d: ArrayF) -> ArrayF:
    """R_world_device (rows = world axes in device coordinates) with world z = up_d and the heading
    axis of the device projected onto +x."""
    h = _heading_axis(up_d)
    x = h - (h @ up_d) * up_d
    x /= np.linalg.norm(x)
    y = np.cross(up_d, x)
    return np.stack([x, y, up_d])  # rows: world axes in device coordinates


def _clean(meas: AngleMeasurements, n_sensors: int, usable: set[int]) -> AngleMeasurements:
    keep = meas.well_formed_mask(n_sensors) & np.isin(meas.station, list(usable))
    return meas.select(keep)


def _angle_residuals(P: ArrayF, T_wd: Transform, meas: AngleMeasurements,
                     stations: Mapping[int, StationModel]) -> ArrayF:
    r = np.empty(len(meas))
    for k in meas.stations():
        idx = np.flatnonzero(meas.station == k)
        st = stations[k]
        assert st.T_world_station is not None and st.calibration is not None, f"station {k} is not posed"
        pr = predict(P[meas.sensor[idx]], meas.axis[idx], T_wd, st.T_world_station, st.calibration, st.generation)
        r[idx] = wrap_angle(pr.angles - meas.angle[idx])
    return r
