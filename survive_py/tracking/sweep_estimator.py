"""The per-sweep estimator: one light-only solve per solve window (``--estimator sweep``).

It wraps :class:`survive_py.tracking.device_tracker.DeviceTracker` (warm start, motion
compensation, still averaging, PnP recovery) behind the :mod:`survive_py.tracking.estimator`
interface; the IMU is not used.  One :class:`PoseRecord` per window, failed solves included.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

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
        self.station_monitor = None  # survive_py.tracking.station_monitor.StationMonitor (set by the pipeline)

    def on_imu(self, timecode: np.ndarray, accel_g: np.ndarray, gyro_rad_s: np.ndarray,
               saturated: np.ndarray | None = None) -> list[PoseRecord]:
        return []

    def on_light(self, sweeps: list[Sweep], windows: list[SolveWindow], light_until: int | None = None
                 ) -> list[PoseRecord]:
        mon = self.station_monitor
        if mon is None:
            return [record_from_solution(w, self.tracker.update(w)) for w in windows]
        out = []
        tr = self.tracker
        for w in windows:  # each window judged per station at the predicted pose before its solve
            T_pred = tr._prediction(w.timecode)
            # judged only at rest: without an IMU the prediction of a moving device is too rough
            used = mon.sweep_window(self.device, w, T_pred, tr.P, None,
                                    trusted=tr.failures == 0 and len(tr.history) >= 10 and self._slow())
            sol = tr.update(used)
            slow = self._slow()
            mon.window_solved(self.device, sol.T_world_device if sol.ok else None, tr.P, slow)
            rec = record_from_solution(used, sol)
            if used is not w:  # the quarantined station's angles count as dropped
                n = len(w.meas) - len(used.meas)
                rec = replace(rec, measurements=len(w.meas), dropped={**rec.dropped, "station_moved": n})
            out.append(rec)
        return out

    def _slow(self) -> bool:
        """The fitted twist says the device is (nearly) at rest: under 2 cm/s and 0.02 rad/s."""
        tw = self.tracker.twist
        return tw is None or (float(np.linalg.norm(tw[3:])) < 0.02 and float(np.linalg.norm(tw[:3])) < 0.02)

    def replace_station(self, lighthouse: int, station: StationModel) -> None:
        """Use ``station`` (a re-solved pose) for ``lighthouse`` from the next window on."""
        st = self.tracker.stations
        if isinstance(st, dict) and st.get(lighthouse) is not station:
            st[lighthouse] = station

    def finish(self) -> list[PoseRecord]:
        return []
