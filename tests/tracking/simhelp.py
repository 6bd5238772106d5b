"""Helpers for the simulated-capture tests and the benchmark: run the simulator, read its truth, and
measure the tracker against it in the tracker's own world frame.

The tracker's ``device_start`` world is the device frame of geometry sample 0, levelled with the
accelerometer.  The truth is brought into it through the geometry's own device pose of that sample:
``W = T_ours_device0 @ T_truth_device0^-1`` (for a static geometry sample the gauge fixes that pose
exactly, up to the gravity estimate, whose error then shows as station error, as it should).
This *anchored* figure (``station_err_m``/``station_err_deg``) is the one tests/solver/test_geometry.py
uses too; it charges the error of the device's own orientation relative to the stations to every
station: a station's weakest mode is to orbit the device (rotate by d about the device, position
moving d * range), which only the device's small sensor baseline constrains.

The *fair* figure (``station_err_fair_m``/``station_err_fair_deg``) aligns the tracked world to the
truth by the best rigid transform over the stations' and the static device's poses together
(least squares of the position errors in m and of the rotation errors in rad times ``FAIR_ROT_LENGTH_M``
= 1 m), i.e. it measures the shape of the solved constellation, independent of the world gauge.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.se3 import Transform, matrix_to_quat, quat_to_matrix, so3_exp, so3_log
from solver.station_config import StationRecord, StationSet, save_stations
from solver.calibration_model import calibration_from_dict


def simulate(scene_toml: str, out: Path, duration_s: float | None = None) -> Path:
    """Write ``scene_toml`` beside ``out`` and simulate it into ``out`` (a .pcap.gz)."""
    from click.testing import CliRunner

    from survive_py.cli import main

    out.parent.mkdir(parents=True, exist_ok=True)
    scene = out.with_name(out.name.replace(".pcap.gz", ".toml"))
    scene.write_text(scene_toml)
    args = ["simulate", str(scene), "-o", str(out)]
    if duration_s is not None:
        args += ["--duration", str(duration_s)]
    res = CliRunner().invoke(main, args)
    if res.exit_code != 0:
        raise RuntimeError(f"simulate failed: {res.output}\n{res.exception!r}")
    return out


def truth_paths(capture: Path) -> tuple[Path, Path]:
    stem = capture.name.replace(".pcap.gz", "")
    return capture.with_name(stem + ".truth.csv"), capture.with_name(stem + ".truth.json")


def calibration_file_from_truth(capture: Path, path: Path) -> Path:
    """A survive-py stations file with the simulated stations' calibrations and ids, no poses (so the
    tracker need not wait for the OOTX frames; their poses are still solved)."""
    _, tj = truth_paths(capture)
    doc = json.loads(tj.read_text())
    recs = []
    for s in doc["stations"]:
        gen = int(s["generation"])
        cal = calibration_from_dict(s["calibration"], generation=gen, tilt_form="model")
        recs.append(StationRecord(int(s["ootx"]["id"]), gen, int(s["lighthouse"]), cal, None, "simulator truth", ""))
    save_stations(path, StationSet(tuple(recs)))
    return path


@dataclass
class Truth:
    timecode: np.ndarray  # (K,) ticks
    position: np.ndarray  # (K, 3) m
    quat: np.ndarray  # (K, 4) wxyz
    velocity: np.ndarray  # (K, 3) m/s
    stations: dict[int, Transform]  # lighthouse -> T_world_station

    def pose_at(self, tc: int) -> Transform:
        """Linear interpolation in position and in the rotation vector between samples."""
        i = int(np.clip(np.searchsorted(self.timecode, tc), 1, len(self.timecode) - 1))
        t0, t1 = self.timecode[i - 1], self.timecode[i]
        a = float(np.clip((tc - t0) / max(t1 - t0, 1), 0.0, 1.0))
        R0, R1 = quat_to_matrix(self.quat[i - 1]), quat_to_matrix(self.quat[i])
        R = R0 @ so3_exp(a * so3_log(R0.T @ R1))
        return Transform(R, (1 - a) * self.position[i - 1] + a * self.position[i])

    def speed_at(self, tc: int) -> float:
        i = int(np.clip(np.searchsorted(self.timecode, tc), 0, len(self.timecode) - 1))
        return float(np.linalg.norm(self.velocity[i]))


def load_truth(capture: Path) -> Truth:
    tc, tj = truth_paths(capture)
    a = np.genfromtxt(tc, delimiter=",", names=True, dtype=None, encoding="ascii")
    doc = json.loads(tj.read_text())
    st = {int(s["lighthouse"]): Transform.from_xyz_qwxyz(s["T_world_station"]) for s in doc["stations"]}
    return Truth(np.asarray(a["timecode"], np.int64), np.column_stack([a["x"], a["y"], a["z"]]),
                 np.column_stack([a["qw"], a["qx"], a["qy"], a["qz"]]),
                 np.column_stack([a["vx"], a["vy"], a["vz"]]), st)


@dataclass
class Accuracy:
    station_err_m: dict[int, float]
    station_err_deg: dict[int, float]
    pos_err_m: np.ndarray  # per ok record
    rot_err_deg: np.ndarray
    speed_m_s: np.ndarray
    timecode: np.ndarray
    statuses: dict[str, int]
    station_err_fair_m: dict[int, float] = None  # after the best rigid alignment (module docstring)
    station_err_fair_deg: dict[int, float] = None
    device0_err_fair: tuple[float, float] | None = None  # (m, deg) of the geometry's device pose


FAIR_ROT_LENGTH_M = 1.0


def best_rigid_alignment(est: list[Transform], truth: list[Transform], x0: Transform | None = None) -> Transform:
    """The ``A`` minimising sum |t_est - t_(A truth)|^2 + (L angle(R_est, R_(A truth)))^2, L = 1 m."""
    from scipy.optimize import least_squares

    def moved(x):
        R, t = so3_exp(x[:3]), np.asarray(x[3:])
        return [Transform(R @ T.R, R @ T.t + t) for T in truth]

    def res(x):
        r = []
        for e, a in zip(est, moved(x)):
            r.extend(e.t - a.t)
            r.extend(FAIR_ROT_LENGTH_M * so3_log(a.R.T @ e.R))
        return np.asarray(r)

    x = np.zeros(6) if x0 is None else np.concatenate([so3_log(x0.R), x0.t])
    x = least_squares(res, x, xtol=1e-14, ftol=1e-14).x
    return Transform(so3_exp(x[:3]), np.asarray(x[3:]))


def evaluate(pipe, records, truth: Truth) -> Accuracy:
    """Errors of stations and device poses in the tracker's world (see the module docstring)."""
    geo = pipe.geometry
    sol = geo.solution
    assert sol is not None and geo.reference_timecode is not None, "geometry was not solved from the capture"
    T_dev0 = sol.T_world_device[0]
    W = T_dev0 @ truth.pose_at(geo.reference_timecode).inverse()
    se, sd = {}, {}
    for k, T_true in truth.stations.items():
        e = pipe.registry.entries.get(k)
        if e is None or e.T_world_station is None:
            continue
        Tt = W @ T_true
        se[k] = e.T_world_station.distance_to(Tt)
        sd[k] = float(np.degrees(e.T_world_station.rotation_angle_to(Tt)))
    ks = sorted(se)
    T_true0 = truth.pose_at(geo.reference_timecode)
    est = [pipe.registry.entries[k].T_world_station for k in ks] + [T_dev0]
    A = best_rigid_alignment(est, [truth.stations[k] for k in ks] + [T_true0], W)
    fe = {k: est[i].distance_to(A @ truth.stations[k]) for i, k in enumerate(ks)}
    fd = {k: float(np.degrees(est[i].rotation_angle_to(A @ truth.stations[k]))) for i, k in enumerate(ks)}
    dev0 = (T_dev0.distance_to(A @ T_true0), float(np.degrees(T_dev0.rotation_angle_to(A @ T_true0))))
    pe, re, sp, tcs = [], [], [], []
    statuses: dict[str, int] = {}
    for r in records:
        statuses[r.status] = statuses.get(r.status, 0) + 1
        if not r.ok:
            continue
        Tt = W @ truth.pose_at(r.timecode)
        pe.append(r.T_world_device.distance_to(Tt))
        re.append(np.degrees(r.T_world_device.rotation_angle_to(Tt)))
        sp.append(truth.speed_at(r.timecode))
        tcs.append(r.timecode)
    return Accuracy(se, sd, np.array(pe), np.array(re), np.array(sp), np.array(tcs, np.int64), statuses, fe, fd, dev0)


def rms(v) -> float:
    v = np.asarray(v, float)
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


_TICKS_PER_S = 48e6  # device clock


def _truth_at(truth: Truth, tc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth at the timecodes ``tc`` (K,): positions (K, 3) by cubic Hermite interpolation of the
    samples' positions and velocities, rotations (K, 3, 3) by :meth:`Truth.pose_at` (linear in the
    rotation vector), velocities (K, 3) linearly.  Clamped to the first / last sample outside."""
    T = np.asarray(truth.timecode, np.int64)
    tc = np.asarray(tc, np.int64)
    i = np.clip(np.searchsorted(T, tc), 1, len(T) - 1)
    h = (T[i] - T[i - 1]) / _TICKS_PER_S
    s = np.clip((tc - T[i - 1]) / np.maximum(T[i] - T[i - 1], 1), 0.0, 1.0)[:, None]
    p0, p1 = truth.position[i - 1], truth.position[i]
    v0, v1 = truth.velocity[i - 1] * h[:, None], truth.velocity[i] * h[:, None]
    s2, s3 = s * s, s * s * s
    pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * v0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * v1
    vel = (1 - s) * truth.velocity[i - 1] + s * truth.velocity[i]
    R = np.array([truth.pose_at(int(t)).R for t in tc]).reshape(-1, 3, 3)
    return pos, R, vel


def horn_alignment(p_est: np.ndarray, p_true: np.ndarray) -> Transform:
    """The rigid ``A`` (no scale) minimising ``sum |p_est - A(p_true)|^2`` (Horn / Umeyama, by SVD)."""
    p_est, p_true = np.asarray(p_est, float), np.asarray(p_true, float)
    me, mt = p_est.mean(axis=0), p_true.mean(axis=0)
    H = (p_true - mt).T @ (p_est - me)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return Transform(R, me - R @ mt)


@dataclass
class TrajectoryErrors:
    """Per pose record (records with ``ok``, in their order) of :func:`trajectory_errors`."""

    timecode: np.ndarray  # (N,) ticks
    time_s: np.ndarray  # (N,) s since the truth's first timecode (the capture start)
    pos_err_m: np.ndarray  # (N,) |t_est - A(t_true)|
    rot_err_deg: np.ndarray  # (N,) angle of (R_A R_true)^T R_est
    speed_m_s: np.ndarray  # (N,) truth speed
    status: np.ndarray  # (N,) record status (str)
    alignment: Transform  # A = T_trackerworld_truthworld

    @property
    def pos_rms_m(self) -> float:
        return rms(self.pos_err_m)

    @property
    def rot_rms_deg(self) -> float:
        return rms(self.rot_err_deg)


def trajectory_errors(records, truth: Truth) -> TrajectoryErrors:
    """Absolute trajectory error of the pose records of one device against the simulator's truth.

    The tracker's world differs from the truth's by a rigid transform (its world is the device frame
    at the first still stop, levelled by gravity), so the truth is first brought into the tracker's
    world by the best rigid alignment ``A`` (:func:`horn_alignment`: Horn / Umeyama, no scale) of the
    positions of *all* pose records (``r.ok``) against the truth interpolated at the records'
    timecodes (positions cubic Hermite from the truth's positions and velocities, rotations linear in
    the rotation vector between the 4 ms truth samples; see :func:`_truth_at`).  Then per record:
    the position error ``|t_est - (R_A t_true + t_A)|`` (m) and the orientation error, the angle of
    ``(R_A R_true)^T R_est`` (deg); also the truth speed, the record's status and its time (s since
    the truth's first timecode, i.e. the capture start).  ``records`` must be of the truth's one
    device; records without a pose are skipped.
    """
    recs = [r for r in records if r.ok and r.T_world_device is not None]
    devices = {r.device for r in recs}
    if len(devices) > 1:
        raise ValueError(f"records of several devices {sorted(devices)}: the truth is of one")
    if len(recs) < 3:
        raise ValueError(f"{len(recs)} pose records: too few to align")
    tc = np.array([r.timecode for r in recs], np.int64)
    p_est = np.array([r.T_world_device.t for r in recs], float)
    R_est = np.array([r.T_world_device.R for r in recs], float)
    p_true, R_true, v_true = _truth_at(truth, tc)
    A = horn_alignment(p_est, p_true)
    pos_err = np.linalg.norm(p_est - (p_true @ A.R.T + A.t), axis=1)
    R_rel = np.einsum("nji,njk->nik", A.R @ R_true, R_est)  # (R_A R_true)^T R_est
    rot_err = np.array([np.linalg.norm(so3_log(M)) for M in R_rel])  # (arccos of the trace is imprecise near 0)
    return TrajectoryErrors(tc, (tc - int(truth.timecode[0])) / _TICKS_PER_S, pos_err, np.degrees(rot_err),
                            np.linalg.norm(v_true, axis=1), np.array([r.status for r in recs]), A)


def truth_stops(truth: Truth, still_m_s: float = 1e-3, move_m_s: float = 0.2) -> list[tuple[float, float]]:
    """The dwells after each move of the truth, as ``(arrival_s, end_s)`` in s since the truth's start.

    A move is a stretch with the truth speed above ``move_m_s`` (well above a robot stop's ringing);
    its arrival is the first truth sample after it with the speed below ``still_m_s``; the dwell ends
    at the last sample below ``still_m_s`` before the next move (or at the truth's last sample).
    The stop before the first move is not one (no move arrives there)."""
    t = (np.asarray(truth.timecode, np.int64) - int(truth.timecode[0])) / _TICKS_PER_S
    sp = np.linalg.norm(truth.velocity, axis=1)
    moving = sp > move_m_s
    low = sp < still_m_s
    out: list[tuple[float, float]] = []
    i = 0
    n = len(t)
    while i < n:
        if not moving[i]:
            i += 1
            continue
        while i < n and moving[i]:  # through the move
            i += 1
        a = i
        while a < n and not low[a]:
            a += 1
        if a >= n:
            break
        j = a
        while j < n and not moving[j]:
            j += 1
        if j >= n:
            end = n - 1
        else:
            end = a + int(np.flatnonzero(low[a:j])[-1])
        out.append((float(t[a]), float(t[end])))
        i = j
    return out


__all__ = ["simulate", "best_rigid_alignment", "calibration_file_from_truth", "load_truth", "evaluate", "rms", "Truth", "Accuracy",
           "matrix_to_quat"]
__all__ += ["horn_alignment", "trajectory_errors", "TrajectoryErrors", "truth_stops"]
