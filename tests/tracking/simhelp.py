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


__all__ = ["simulate", "best_rigid_alignment", "calibration_file_from_truth", "load_truth", "evaluate", "rms", "Truth", "Accuracy",
           "matrix_to_quat"]
