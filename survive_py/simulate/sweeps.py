"""One sweep of one base station over the device: for every sensor, the angle it is hit at (the
solver's calibrated model, ``solver.reprojection.station_angles``), when, and whether it sees it.

The hit time depends on the angle and the angle on where the (moving) sensor is at that time, so
the time is found by fixed-point iteration: pose at the guessed time -> angle -> time of that
angle, three times (the change after the third is far below a tick for motions of metres per
second).  With a mirror the station sees the sensor's mirror image instead (a reflection).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from decoder.timecode import TICKS_PER_SECOND
from solver.calibration_model import LighthouseCalibration
from solver.reprojection import station_angles
from solver.se3 import Transform
from survive_py.simulate.faults import Faults, Mirror
from survive_py.simulate.scene import StationSpec
from survive_py.simulate.trajectory import Trajectory
from survive_py.simulate.visibility import Body, detected, in_station_fov, sensor_view

ITERATIONS = 3


@dataclass
class DeviceGeometry:
    points: np.ndarray  # (S, 3) trackref
    normals: np.ndarray  # (S, 3) trackref
    body: Body | None
    cos_cutoff: float
    tick0: int  # device tick at capture time 0
    gain: np.ndarray | None = None  # (S,) per-sensor sensitivity (multiplies the intensity)

    def seconds(self, ticks: np.ndarray) -> np.ndarray:
        return (np.asarray(ticks, float) - self.tick0) / TICKS_PER_SECOND


@dataclass
class SweepResult:
    angle: np.ndarray  # (S,) model angle (rad), noise-free
    tick: np.ndarray  # (S,) hit time (ticks, float) of that angle
    visible: np.ndarray  # (S,) bool
    intensity: np.ndarray  # (S,) cos(incidence)/r^2 (1/m^2), reflectivity included


def sweep(geo: DeviceGeometry, traj: Trajectory, st: StationSpec, cal: LighthouseCalibration, T_ws: Transform,
          axis: int, time_of_angle: Callable[[np.ndarray], np.ndarray], guess_tick: float, faults: Faults,
          mirror: Mirror | None = None) -> SweepResult:
    S = len(geo.points)
    tk = np.full(S, float(guess_tick))
    axes = np.full(S, axis)
    for _ in range(ITERATIONS):
        p, R = traj.pose(geo.seconds(tk))
        pw = p + np.einsum("nij,nj->ni", R, geo.points)
        target = mirror.image(pw) if mirror is not None else pw
        Ps = (target - T_ws.t) @ T_ws.R
        with np.errstate(invalid="ignore"):
            ang = station_angles(Ps, cal, st.generation, axes)
        tk = np.where(np.isfinite(ang), time_of_angle(np.nan_to_num(ang)), guess_tick)
    nw = np.einsum("nij,nj->ni", R, geo.normals)
    t_s = float(geo.seconds(np.array([guess_tick]))[0])
    if mirror is None:
        st_tr = np.einsum("nji,nj->ni", R, T_ws.t - p)  # station in trackref, per sample
        vis, inten, _ = sensor_view(pw, nw, T_ws.t, T_ws.R, st.generation, geo.cos_cutoff, geo.body,
                                    geo.points, st_tr)
    else:
        virt = mirror.image(T_ws.t)  # the station's image: the light arrives from there
        d = virt - pw
        r = np.linalg.norm(d, axis=1)
        cos_inc = np.einsum("nj,nj->n", nw, d) / np.maximum(r, 1e-9)
        vis = (cos_inc >= geo.cos_cutoff) & in_station_fov(Ps, st.generation)
        vis &= mirror.front(pw) & bool(mirror.front(T_ws.t[None])[0])
        if np.isfinite(mirror.radius_m):
            # where the ray station -> image of the sensor crosses the plane
            a = (T_ws.t - mirror.point) @ mirror.normal
            b = (target - mirror.point) @ mirror.normal
            lam = a / np.where(a - b != 0, a - b, 1e-12)
            hitp = T_ws.t + lam[:, None] * (target - T_ws.t)
            vis &= np.linalg.norm(hitp - mirror.point, axis=1) <= mirror.radius_m
        if geo.body is not None and np.any(vis):
            idx = np.flatnonzero(vis)
            v_tr = np.einsum("nji,nj->ni", R[idx], virt - p[idx])
            vis[idx[geo.body.blocks(geo.points[idx], v_tr)]] = False
        inten = np.where(vis, mirror.reflectivity * np.maximum(cos_inc, 0) / np.maximum(r, 1e-3) ** 2, 0.0)
    if geo.gain is not None:
        inten = inten * geo.gain
    vis &= np.isfinite(ang) & detected(inten)
    vis &= ~faults.blocked(st, t_s, S)
    return SweepResult(ang, tk, vis, inten)


def flash(geo: DeviceGeometry, traj: Trajectory, st: StationSpec, T_ws: Transform, tick: float,
          faults: Faults) -> tuple[np.ndarray, np.ndarray]:
    """LH1 sync flash at ``tick``: (visible (S,), intensity (S,)) of every sensor."""
    S = len(geo.points)
    p, R = traj.pose(geo.seconds(np.array([tick])))
    p, R = p[0], R[0]
    pw = geo.points @ R.T + p
    nw = geo.normals @ R.T
    st_tr = np.tile(R.T @ (T_ws.t - p), (S, 1))
    vis, inten, _ = sensor_view(pw, nw, T_ws.t, T_ws.R, st.generation, geo.cos_cutoff, geo.body, geo.points, st_tr)
    if geo.gain is not None:
        inten = inten * geo.gain
    vis &= detected(inten)
    vis &= ~faults.blocked(st, float(geo.seconds(np.array([tick]))[0]), S)
    return vis, inten
