"""Array containers shared by the solvers: sweep-angle measurements and per-station models.

``AngleMeasurements`` is a structure of arrays: measurement ``i`` says that sensor
``sensor[i]`` (an index into the device's sensor model, ``points_device[sensor[i]]``) was hit by
axis ``axis[i]`` (LH1: 0 = x sweep, 1 = y sweep; LH2: plane 0 / plane 1) of station
``station[i]`` (a caller-chosen integer key, e.g. the bsd index or the OOTX id) at sweep angle
``angle[i]`` (radians, the convention of :mod:`solver.model_lh1` / :mod:`solver.model_lh2`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solver.calibration_model import LighthouseCalibration
from solver.se3 import Transform

ArrayF = npt.NDArray[np.float64]
ArrayI = npt.NDArray[np.int64]


@dataclass(frozen=True)
class StationModel:
    """What the solvers know of one base station.

    :param generation: 1 (LH1) or 2 (LH2).
    :param calibration: factory calibration in model form, or None if it is not known yet (no OOTX
        and no companion file); such a station's measurements are skipped with a status.
    :param T_world_station: pose of the station (maps station coordinates into the world), or None
        if not solved yet.
    """

    generation: int
    calibration: LighthouseCalibration | None = None
    T_world_station: Transform | None = None


@dataclass(frozen=True)
class AngleMeasurements:
    """Sweep-angle measurements, all arrays of one length M (see the module docstring)."""

    station: ArrayI
    sensor: ArrayI
    axis: ArrayI
    angle: ArrayF

    def __post_init__(self) -> None:
        st = np.asarray(self.station, dtype=np.int64).reshape(-1)
        se = np.asarray(self.sensor, dtype=np.int64).reshape(-1)
        ax = np.asarray(self.axis, dtype=np.int64).reshape(-1)
        an = np.asarray(self.angle, dtype=float).reshape(-1)
        n = an.shape[0]
        if not (st.shape[0] == se.shape[0] == ax.shape[0] == n):
            raise ValueError("station, sensor, axis and angle must have one length")
        object.__setattr__(self, "station", st)
        object.__setattr__(self, "sensor", se)
        object.__setattr__(self, "axis", ax)
        object.__setattr__(self, "angle", an)

    def __len__(self) -> int:
        return int(self.angle.shape[0])

    @staticmethod
    def empty() -> AngleMeasurements:
        return AngleMeasurements(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64),
                                 np.zeros(0))

    @staticmethod
    def concatenate(parts: Iterable[AngleMeasurements]) -> AngleMeasurements:
        parts = list(parts)
        if not parts:
            return AngleMeasurements.empty()
        return AngleMeasurements(np.concatenate([p.station for p in parts]),
                                 np.concatenate([p.sensor for p in parts]),
                                 np.concatenate([p.axis for p in parts]),
                                 np.concatenate([p.angle for p in parts]))

    def select(self, mask: npt.ArrayLike) -> AngleMeasurements:
        """The measurements where ``mask`` (bool (M,) or an index array) selects."""
        m = np.asarray(mask)
        return AngleMeasurements(self.station[m], self.sensor[m], self.axis[m], self.angle[m])

    def channel_means(self) -> AngleMeasurements:
        """Each (station, axis, sensor) once, at the mean of its finite angles (sorted by station,
        axis, sensor): the repeated hits of one pose as one measurement each, for a start value."""
        ok = np.isfinite(self.angle)
        st, ax, se, an = self.station[ok], self.axis[ok], self.sensor[ok], self.angle[ok]
        if an.size == 0:
            return AngleMeasurements.empty()
        n_se = int(se.max()) + 1 if se.min() >= 0 else 0
        if n_se == 0 or ax.min() < 0 or ax.max() > 1:
            return AngleMeasurements(st, se, ax, an)
        key = (st * 2 + ax) * n_se + se
        u, inv = np.unique(key, return_inverse=True)
        mean = np.bincount(inv, weights=an) / np.bincount(inv)
        return AngleMeasurements(u // (2 * n_se), u % n_se, (u // n_se) % 2, mean)

    def stations(self) -> list[int]:
        """The lighthouses measured, ascending (Python ints)."""
        if self.station.size < 512:  # (a set is 5x faster than np.unique on a window's few dozen)
            return [int(s) for s in sorted(set(self.station.tolist()))]
        return [int(s) for s in np.unique(self.station)]

    def well_formed_mask(self, n_sensors: int) -> npt.NDArray[np.bool_]:
        """True where the angle is finite, the axis is 0/1 and the sensor index is in range."""
        return (np.isfinite(self.angle) & ((self.axis == 0) | (self.axis == 1))
                & (self.sensor >= 0) & (self.sensor < n_sensors))

    def axis_pairs(self, station: int) -> tuple[ArrayI, ArrayF]:
        """Sensors of ``station`` seen on both axes: (sensor ids (K,), angles (K, 2) [axis 0, axis 1]).

        Non-finite angles are ignored; if a sensor has several hits on one axis the mean is used.
        """
        sel = (self.station == station) & np.isfinite(self.angle) & ((self.axis == 0) | (self.axis == 1))
        se, ax, an = self.sensor[sel], self.axis[sel], self.angle[sel]
        if se.size == 0:
            return np.zeros(0, np.int64), np.zeros((0, 2))
        ids, inv = np.unique(se, return_inverse=True)
        sums = np.zeros((ids.size, 2))
        counts = np.zeros((ids.size, 2))
        np.add.at(sums, (inv, ax), an)
        np.add.at(counts, (inv, ax), 1.0)
        both = np.all(counts > 0, axis=1)
        return ids[both], sums[both] / counts[both]
