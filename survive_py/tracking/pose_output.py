"""Writers for ``survive-py track``: poses as CSV or JSON lines, stations as a JSON list.

Pose columns (CSV header; JSONL keys are the same, per-station values as objects):

========================== ===========================================================================
``timecode``               the solve window's newest hit, 64-bit device clock, 48 MHz ticks
``device``                 libsurvive codename (``T20``, ``WM0``, ``HMD``...)
``x,y,z``                  position of the ``modelPoints`` frame in the world, metres
``qw,qx,qy,qz``            its orientation (world <- device), w-first unit quaternion
``status``                 a pose status (``ok``, ``reinitialised``, ``imu_only``, ``filtered``, ``predicted``)
                           or why there is no pose (pose columns empty)
``residual_rms_rad``       RMS of the inlier angle residuals, radians
``measurements_used``      inlier angles used / ``measurements`` angles in the window
``sensors_used``           distinct sensors used, all stations
``stations``               per station ``lighthouse:sensors:rms_rad`` joined by ``;`` (JSONL: objects)
``cov_pos_{xx..zz}``       position covariance in world axes, m^2 (6 unique entries)
``cov_rot_{xx..zz}``       rotation covariance, body axes (right perturbation), rad^2
``cov_tangent``            JSONL only: the full 6x6 of ``[omega (rad), v (m)]``, body frame
``dropped``                measurements dropped and why (``non_finite_angle:3``, ``gated:2``...)
``skipped``                stations skipped and why (``10:no calibration yet``)
``vx,vy,vz``               velocity of the ``modelPoints`` origin, world axes, m/s (fusion; empty otherwise)
``wx,wy,wz``               angular velocity, body axes, rad/s (fusion: gyro minus its estimated bias)
``estimator``              ``fusion`` or ``sweep``
========================== ===========================================================================
"""

from __future__ import annotations

import csv
import json
import math
from typing import IO

import numpy as np

from survive_py.tracking.pose_record import PoseRecord

POSE_COLUMNS = ("timecode", "device", "x", "y", "z", "qw", "qx", "qy", "qz")
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_NAMES = ("xx", "xy", "xz", "yy", "yz", "zz")
EXTRA_COLUMNS = (("status", "residual_rms_rad", "measurements_used", "measurements", "sensors_used", "stations")
                 + tuple(f"cov_pos_{n}" for n in _NAMES) + tuple(f"cov_rot_{n}" for n in _NAMES)
                 + ("dropped", "skipped", "vx", "vy", "vz", "wx", "wy", "wz", "estimator"))
CSV_COLUMNS = POSE_COLUMNS + EXTRA_COLUMNS


def _f(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def record_dict(r: PoseRecord) -> dict:
    """A JSON-able dict of one record (pose keys None when the solve failed)."""
    d: dict = {"timecode": int(r.timecode), "device": r.device}
    if r.ok and r.T_world_device is not None:
        x, y, z, qw, qx, qy, qz = (float(v) for v in r.T_world_device.as_xyz_qwxyz())
        d.update(x=x, y=y, z=z, qw=qw, qx=qx, qy=qy, qz=qz)
    else:
        d.update({k: None for k in POSE_COLUMNS[2:]})
    d["status"] = r.status
    d["residual_rms_rad"] = _f(r.residual_rms_rad)
    d["measurements_used"] = r.measurements_used
    d["measurements"] = r.measurements
    d["sensors_used"] = int(sum(r.sensors_used.values()))
    d["stations"] = {str(k): {"sensors": r.sensors_used.get(k, 0), "rms_rad": _f(r.station_rms_rad.get(k))}
                     for k in sorted(set(r.sensors_used) | set(r.station_rms_rad))}
    pc, C = r.position_covariance_world, r.covariance
    for n, (i, j) in zip(_NAMES, _UPPER):
        d[f"cov_pos_{n}"] = None if pc is None else float(pc[i, j])
    for n, (i, j) in zip(_NAMES, _UPPER):
        d[f"cov_rot_{n}"] = None if C is None else float(C[i, j])
    d["cov_tangent"] = None if C is None else [[float(v) for v in row] for row in C]
    d["dropped"] = dict(r.dropped)
    d["skipped"] = {str(k): v for k, v in r.skipped_stations.items()}
    v, w = r.velocity_world, r.angular_velocity_body
    for n, i in (("vx", 0), ("vy", 1), ("vz", 2)):
        d[n] = None if v is None or not r.ok else _f(v[i])
    for n, i in (("wx", 0), ("wy", 1), ("wz", 2)):
        d[n] = None if w is None or not r.ok else _f(w[i])
    d["estimator"] = r.estimator
    if r.message:
        d["message"] = r.message
    return d


def _r(v) -> str:
    """A float cell: ``repr`` (shortest round trip); empty for None and non-finite values."""
    return "" if v is None or not math.isfinite(v) else repr(float(v))


def _upper_reprs(M) -> list[str]:
    """The cells of :data:`_UPPER` of a 3x3 (or the upper-left 3x3 of a larger) matrix, as ``repr``."""
    rows = np.asarray(M, float).tolist()
    return [repr(rows[i][j]) for i, j in _UPPER]


def csv_row(r: PoseRecord) -> list:
    """One CSV row (:data:`CSV_COLUMNS`) of a record: the cells of :func:`record_dict`, built
    straight from the record (25 against 54 us a row through the dict, whose 6x6 tangent covariance
    the CSV does not use; the float reprs are most of what is left)."""
    if r.ok and r.T_world_device is not None:  # (Python floats first: repr of each as of a numpy scalar)
        pose = [repr(v) for v in r.T_world_device.t.tolist() + r.T_world_device.quat.tolist()]
    else:
        pose = [""] * 7
    su, sr = r.sensors_used, r.station_rms_rad
    stations = ";".join(f"{k}:{su.get(k, 0)}:{'' if _f(sr.get(k)) is None else format(sr[k], '.4e')}"
                        for k in sorted(set(su) | set(sr)))
    pc, C = r.position_covariance_world, r.covariance
    cov_pos = [""] * 6 if pc is None else _upper_reprs(pc)
    cov_rot = [""] * 6 if C is None else _upper_reprs(C)
    v, w = r.velocity_world, r.angular_velocity_body
    vel = [""] * 3 if v is None or not r.ok else [_r(x) for x in np.asarray(v, float).tolist()]
    ang = [""] * 3 if w is None or not r.ok else [_r(x) for x in np.asarray(w, float).tolist()]
    return ([int(r.timecode), r.device, *pose, r.status, _r(r.residual_rms_rad), r.measurements_used,
             r.measurements, int(sum(su.values())), stations, *cov_pos, *cov_rot,
             ";".join(f"{k}:{n}" for k, n in r.dropped.items()),
             ";".join(f"{k}:{why}" for k, why in r.skipped_stations.items()), *vel, *ang, r.estimator])


class PoseWriter:
    """Writes records as CSV (header :data:`CSV_COLUMNS`) or JSON lines."""

    def __init__(self, stream: IO[str], fmt: str = "csv") -> None:
        if fmt not in ("csv", "jsonl"):
            raise ValueError(f"format must be csv or jsonl, got {fmt!r}")
        self.stream = stream
        self.fmt = fmt
        self.count = 0
        self._csv = None
        if fmt == "csv":
            self._csv = csv.writer(stream, lineterminator="\n")
            self._csv.writerow(CSV_COLUMNS)

    def write(self, r: PoseRecord) -> None:
        if self._csv is not None:
            self._csv.writerow(csv_row(r))
        else:
            self.stream.write(json.dumps(record_dict(r)) + "\n")
        self.count += 1


def format_for_path(path: str | None, default: str = "csv") -> str:
    if path is None:
        return default
    return "jsonl" if path.endswith((".jsonl", ".json", ".ndjson")) else "csv"
