"""The per-sweep estimator: one light-only solve per solve window (``--estimator sweep``).

It wraps :class:`survive_py.tracking.device_tracker.DeviceTracker` (warm start, motion
compensation, still averaging, PnP recovery) behind the :mod:`survive_py.tracking.estimator`
interface; the IMU is not used.  One :class:`PoseRecord` per window, failed solves included.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from solver.measurements import StationModel
from solver.pose_solver import PoseSolution, PoseSolverOptions
from survive_py.tracking.device_tracker import DeviceTracker
from survive_py.tracking.pose_record import PoseRecord
from survive_py.tracking.sweep_grouping import SolveWindow, Sweep


def record_from_solution(w: SolveWindow, sol: PoseSolution, estimator: str = "sweep") -> PoseRecord:
    """The record of one per-window solve (pose only when the solve is ok)."""
    ok = bool(sol.ok and sol.T_world_device is not None)
    return PoseRecord(w.device, int(w.timecode), sol.status.value, ok,
                      sol.T_world_device if ok else None,
                      sol.covariance if ok else None,
                      sol.position_covariance_world() if ok else None,
                      sol.residual_rms_rad, sol.measurements_used, len(w.meas), dict(sol.sensors_used),
                      dict(sol.per_station_rms_rad), dict(sol.dropped), dict(sol.skipped_stations), sol.message,
                      estimator=estimator)


class SweepEstimator:
    name = "sweep"

    def __init__(self, device: str, points: np.ndarray, normals: np.ndarray | None,
                 stations: Mapping[int, StationModel], options: PoseSolverOptions = PoseSolverOptions(),
                 motion_compensation: bool = True) -> None:
        self.device = device
        self.tracker = DeviceTracker(points, normals, stations, options, motion_compensation)

    def on_imu(self, timecode: np.ndarray, accel_g: np.ndarray, gyro_rad_s: np.ndarray) -> list[PoseRecord]:
        return []

    def on_light(self, sweeps: list[Sweep], windows: list[SolveWindow], light_until: int | None = None
                 ) -> list[PoseRecord]:
        return [record_from_solution(w, self.tracker.update(w)) for w in windows]

    def finish(self) -> list[PoseRecord]:
        return []
