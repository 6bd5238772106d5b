"""Compare what libsurvive made of a simulated capture (a ``.rec`` from
``../shared/tools/libsurvive-peer CAPTURE.pcap.gz OUT.rec``) with the simulator's truth.

libsurvive solves in its own world frame (it bootstraps the stations from the device), so the
comparison uses frame-free quantities and one alignment:

* the pose of every station relative to the device's head frame, ``T_head_station``
  (``inv(POSE) @ LH_POSE`` against ``inv(T_world_trackref T_trackref_head) T_world_station`` at the
  same device time): position error (m) and rotation error (rad);
* the distance between stations;
* the device trajectory after mapping libsurvive's world onto the truth's with the first station
  (``T_world_w = T_world_station @ inv(LH_POSE)``): position error at each ``POSE`` line.

    python -m survive_py.simulate.compare_rec OUT.pcap.gz OUT.rec
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from decoder.timecode import TICKS_PER_SECOND
from solver.se3 import Transform
from survive_py.simulate.truth import read_csv, read_json, truth_paths


def _rec_lines(path: Path):
    for raw in Path(path).read_bytes().splitlines():
        yield raw.decode("ascii", "replace").split()


def angle_agreement(capture: str | Path, rec: str | Path) -> dict:
    """libsurvive's own angles (``A`` lines for LH1, ``B`` for LH2) against the truth's wire angles
    (the angle the hit timing encodes) and model angles, matched by station, sensor, axis and the
    hit's timecode (LH1: the pulse start, 32 bits; LH2: the low 24 bits as libsurvive keeps them)."""
    truth = read_json(truth_paths(capture)[1])
    H = truth["hits"]
    gen = truth["generation"]
    lh_of = {s["index"]: s["lighthouse"] for s in truth["stations"]}
    key: dict[tuple, int] = {}
    for i, k in enumerate(H["kind"]):
        if k != 0 or H["station"][i] < 0 or H["axis"][i] < 0:
            continue
        tk = H["tick"][i]
        key[(lh_of[H["station"][i]], H["sensor"][i], H["axis"][i], tk & (0xFFFFFFFF if gen == 1 else 0xFFFFFF))] = i
    dw, dm, unmatched, n = [], [], 0, 0
    for f in _rec_lines(Path(rec)):
        if gen == 1 and len(f) >= 9 and f[2] == "A":
            n += 1
            k = (int(f[8]), int(f[3]), int(f[4]) & 1, int(f[5]) & 0xFFFFFFFF)
            ang = float(f[7])
        elif gen == 2 and len(f) >= 8 and f[2] == "B":
            n += 1
            k = (int(f[3]), int(f[4]), int(f[6]), int(f[5]) & 0xFFFFFF)
            ang = float(f[7])
        else:
            continue
        i = key.get(k)
        if i is None:
            unmatched += 1
            continue
        dw.append(ang - H["angle_wire_rad"][i])
        dm.append(ang - H["angle_model_rad"][i])
    out = {"libsurvive_angles": n, "matched": len(dw), "unmatched": unmatched, "truth_sweep_hits": len(key)}
    if dw:
        a, b = np.abs(dw), np.abs(dm)
        out.update({"max_abs_minus_wire_rad": float(a.max()), "median_abs_minus_wire_rad": float(np.median(a)),
                    "max_abs_minus_model_rad": float(b.max()), "rms_minus_model_rad": float(np.sqrt(np.mean(b * b)))})
    return out


def compare(capture: str | Path, rec: str | Path) -> dict:
    csv_path, json_path = truth_paths(capture)
    truth = read_json(json_path)
    traj = read_csv(csv_path)
    dev = truth["device"]["codename"]
    T_tr_head = Transform.from_xyz_qwxyz(truth["device"]["T_trackref_head"])
    by_id = {s["ootx"]["id"]: s for s in truth["stations"]}
    t0 = truth["clock"]["tick0"]
    poses, lh = [], {}
    for f in _rec_lines(Path(rec)):
        if len(f) >= 10 and f[2] == "LH_POSE":
            lh[int(f[10]) if len(f) > 10 else int(f[1])] = Transform.from_xyz_qwxyz([float(x) for x in f[3:10]])
        elif len(f) >= 10 and f[1] == dev and f[2] == "POSE":
            poses.append((float(f[0]), Transform.from_xyz_qwxyz([float(x) for x in f[3:10]])))
    if not poses or not lh:
        return {"poses": len(poses), "stations_solved": len(lh)}
    # device time of a POSE line: libsurvive's run time counts host seconds from the capture start
    host0 = truth["clock"]["host_epoch_s"]
    del host0
    t_last, T_w_head_last = poses[-1]
    k = min(len(traj["timecode"]) - 1, int(round(t_last * TICKS_PER_SECOND / truth["device"]["imu"]["period_ticks"])))
    T_world_tr = Transform.from_quat(traj["q"][k], traj["p"][k])
    T_world_head = T_world_tr @ T_tr_head
    out: dict = {"poses": len(poses), "stations_solved": len(lh), "stations": {}}
    for ident, T_w_lh in lh.items():
        st = by_id.get(ident)
        if st is None:
            continue
        T_true = T_world_head.inverse() @ Transform.from_xyz_qwxyz(st["T_world_station"])
        T_est = T_w_head_last.inverse() @ T_w_lh
        out["stations"][st["key"]] = {"position_error_m": float(np.linalg.norm(T_true.t - T_est.t)),
                                      "rotation_error_rad": T_true.rotation_angle_to(T_est),
                                      "range_true_m": float(np.linalg.norm(T_true.t))}
    ids = [i for i in lh if i in by_id]
    if len(ids) >= 2:
        a, b = ids[:2]
        d_true = np.linalg.norm(np.subtract(by_id[a]["T_world_station"][:3], by_id[b]["T_world_station"][:3]))
        d_est = np.linalg.norm(lh[a].t - lh[b].t)
        out["station_distance_error_m"] = float(abs(d_true - d_est))
    ref = ids[0]
    T_world_w = Transform.from_xyz_qwxyz(by_id[ref]["T_world_station"]) @ lh[ref].inverse()
    errs = []
    for t, T in poses:
        k = int(round(t * TICKS_PER_SECOND / truth["device"]["imu"]["period_ticks"]))
        if not 0 <= k < len(traj["timecode"]):
            continue
        T_true = Transform.from_quat(traj["q"][k], traj["p"][k]) @ T_tr_head
        errs.append(np.linalg.norm((T_world_w @ T).t - T_true.t))
    if errs:
        e = np.asarray(errs)
        out["trajectory_position_error_m"] = {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)),
                                              "max": float(e.max()), "n": int(e.size)}
    return out


if __name__ == "__main__":  # pragma: no cover - manual tool
    import json

    print(json.dumps({"angles": angle_agreement(sys.argv[1], sys.argv[2]), "poses": compare(sys.argv[1], sys.argv[2])},
                     indent=2))
