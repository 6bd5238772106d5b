"""Robot-cell calibration from simulated captures against the cell's truth (issue 13's figures).

Simulates ``captures/scenes/cell.toml`` with ``--stops`` stops (and, with ``--faults``, reflections and
a bumped station), runs ``calibrate cell``'s pipeline on the capture and its robot log, then a grid
run (``stop_kind = "grid"``) evaluated with that calibration. Printed per seed: X's errors, the RMS
over the stops of the tracker's cell-frame pose ``Y T_world_tracker`` against the truth
``T_base_tool X``, the stops left out and why, and the evaluation grid's per-axis mean / std / max.

    python3 bench/cell.py [--stops 40] [--seeds 1] [--faults] [--keep DIR]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibration.cell_run import calibrate_cell, stop_pairs
from calibration.errors import CalibrationError
from calibration.evaluation import evaluate_cell
from calibration.robot_log import read_robot_log
from calibration.tracked_poses import track_poses
from calibration.uncertainty import NoiseModel
from solver.se3 import Transform
from survive_py.simulate.engine import simulate
from survive_py.simulate.robot_cell import cell_truth_path, robot_log_path
from survive_py.simulate.scene import parse_scene

print = functools.partial(print, flush=True)

SCENE = Path(__file__).resolve().parents[1] / "captures" / "scenes" / "cell.toml"

FAULTS = [  # as captures/scenes/lh2-reflections.toml, and station 1 bumped by 3 cm three quarters in
    {"kind": "station_move", "station": 1, "at_s": 0.0, "duration_s": 0.3, "position": [-2.0, 1.9, 2.23],
     "look_at": [0.0, 0.0, 1.0]},
    {"kind": "reflection", "plane_point": [0.0, 0.0, 2.6], "plane_normal": [0.0, 0.0, -1.0], "reflectivity": 0.6},
    {"kind": "reflection", "plane_point": [0.0, -1.2, 1.0], "plane_normal": [0.0, 1.0, 0.0], "reflectivity": 0.4,
     "radius_m": 1.5},
    {"kind": "spurious", "rate_hz": 20.0},
]


def _pose(v: list[float]) -> Transform:
    return Transform.from_xyz_qwxyz(np.array(v, dtype=float))


def run_scene(doc: dict, out: Path, seed: int, reuse: bool = False) -> tuple[Path, dict]:
    """Simulate (or, with ``reuse``, take the capture already there from the same scene)."""
    key = out.with_suffix(".scene.json")
    text = json.dumps([doc, seed], sort_keys=True)
    if not (reuse and out.exists() and key.exists() and key.read_text() == text):
        simulate(parse_scene(doc, out.name.split(".")[0], seed), out)
        key.write_text(text)
    return out, json.loads(cell_truth_path(out).read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stops", type=int, default=40)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--dwell-s", type=float, default=2.5)
    ap.add_argument("--faults", choices=("all", "bump", "reflections"), default=None,
                    help="a bumped station (3 cm, three quarters in), reflections (as lh2-reflections), or both")
    ap.add_argument("--no-grid", action="store_true")
    ap.add_argument("--keep", type=Path, help="write the captures here (default: a temporary folder)")
    ap.add_argument("--reuse", action="store_true", help="with --keep: reuse captures simulated from the same scene")
    args = ap.parse_args()
    base = tomllib.loads(SCENE.read_text())
    work = args.keep or Path(tempfile.mkdtemp(prefix="cell-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    rob = NoiseModel(math.radians(0.002) / math.sqrt(3), 0.02e-3 / math.sqrt(3))
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        doc = json.loads(json.dumps(base))
        doc["trajectory"].update(stops=args.stops, dwell_s=args.dwell_s, sample_seed=seed)
        if args.faults:
            f = [dict(x) for x in FAULTS]
            f = f[:1] if args.faults == "bump" else (f[1:] if args.faults == "reflections" else f)
            tr = doc["trajectory"]
            for x in f:
                if x["kind"] == "station_move":
                    x["at_s"] = tr["start_s"] + (3 * args.stops // 4) * (tr["move_s"] + args.dwell_s) - 0.5
            doc["fault"] = f
        t0 = time.perf_counter()
        cap, truth = run_scene(doc, work / f"cell-{seed}{'-' + args.faults if args.faults else ''}.pcap.gz", seed, args.reuse)
        t1 = time.perf_counter()
        tp = track_poses(cap)
        t2 = time.perf_counter()
        try:
            res = calibrate_cell(tp, read_robot_log(robot_log_path(cap)), robot_noise=rob)
        except CalibrationError as exc:
            print(f"seed {seed}: no calibration: {type(exc).__name__}: {exc}"[:600])
            continue
        X_true = _pose(truth["X"])
        e_pos, e_rot = [], []
        for s, st in zip(res.stops, truth["stops"], strict=True):
            if not s.used:
                continue
            T_true = _pose(st["tool"]) @ X_true
            T_meas = res.Y @ s.tracker  # type: ignore[operator]
            e_pos.append(T_meas.distance_to(T_true))
            e_rot.append(T_meas.rotation_angle_to(T_true))
        print(f"seed {seed}: {args.stops} stops of {args.dwell_s} s{' with faults' if args.faults else ''} "
              f"(simulate {t1 - t0:.0f} s, track {t2 - t1:.0f} s)")
        print(f"  X error {res.X.distance_to(X_true) * 1e3:.4f} mm, {math.degrees(res.X.rotation_angle_to(X_true)):.5f} deg;"
              f" cell-frame tracker pose RMS {1e3 * math.sqrt(np.mean(np.square(e_pos))):.4f} mm, "
              f"{math.degrees(math.sqrt(np.mean(np.square(e_rot)))):.5f} deg over {len(e_pos)} stops; "
              f"residual {res.residual_m * 1e3:.4f} mm; covariance scale {res.stop_covariance_scale}")
        settle = [s.settle_s for s in res.stops if s.settle_s is not None]
        print(f"  settle margin {min(settle):.2f}..{max(settle):.2f} s (median {np.median(settle):.2f}); "
              f"excluded hits {sum(s.excluded_hits for s in res.stops)}")
        for s in res.stops:
            if not s.used:
                print(f"  left out: stop {s.index} (line {s.line}): {s.reason}")
        for m in res.messages:
            print(f"  {m}")
        if args.no_grid:
            continue
        gdoc = json.loads(json.dumps(doc))
        for k in ("stops", "sample_seed"):
            gdoc["trajectory"].pop(k, None)
        gdoc["trajectory"].update(stop_kind="grid", grid_counts=[3, 4, 2])
        gdoc.pop("fault", None)  # the evaluation run: the room as the calibration left it (seed: the same
        for x in doc.get("fault", []):  # stations; a bumped one where the bump put it), no faults
            if x["kind"] == "station_move":
                gdoc["station"][x["station"]].update(position=x["position"], look_at=x["look_at"])
        gcap, _ = run_scene(gdoc, work / f"grid-{seed}{'-' + args.faults if args.faults else ''}.pcap.gz", seed, args.reuse)
        # in the calibration run's world (its stations), as `calibrate evaluate --load-stations` does
        gstops, _ = stop_pairs(track_poses(gcap, loaded_stations=tp.stations), read_robot_log(robot_log_path(gcap)))
        used = [s for s in gstops if s.used]
        ev = evaluate_cell([s.T_base_tool for s in used], [s.tracker for s in used], res.X, res.Y)  # type: ignore[misc]
        print(f"  grid: {len(used)}/{len(gstops)} stops; mean " + " ".join(f"{v * 1e3:+.3f}" for v in ev.mean_m)
              + " mm, std " + " ".join(f"{v * 1e3:.3f}" for v in ev.std_m) + " mm, max|e| "
              + " ".join(f"{v * 1e3:.3f}" for v in ev.max_abs_m) + " mm")


if __name__ == "__main__":
    main()
