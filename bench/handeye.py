"""Hand-eye benchmark: survive-py against OpenCV on the robot-cell paper's protocol.

Each seed simulates 51 stops from ``calibrate samples``'s default ranges with per-stop tracker noise of
0.3 mm / 0.02 deg (RMS) after averaging, a known X = T_tool_tracker and Y = T_base_world, and runs
OpenCV's ``calibrateHandEye`` (all five methods; their Y is the average of the per-stop cell transforms
from their X, as ``calibration.cell`` does) and ``calibrateRobotWorldHandEye`` (both), and survive-py's
solvers, on the same data. Printed: mean errors over the seeds and the mean wall time per solve.
The last line compares survive-py's default with the best OpenCV method per column, with two
standard errors of the paired (same-seed) difference: the good methods are within a few per cent
of each other here, so a 20-seed run can order them either way.

A second table repeats the comparison on stops whose tracker noise differs from stop to stop (one
axis 3x worse, in a random direction, the level x0.5..2; ``calibration.synthetic.
simulate_weighted_cell``) with a robot repeatability of 0.1 mm / 0.01 deg: survive-py weighted by the
per-stop covariances (their level re-estimated) and the robot noise apart, against equal weights
and OpenCV. A third compares closed form and refinement on few consecutive pairs.

    python3 bench/handeye.py [--seeds 200] [--stops 51]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threads only contend on 2 cores

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibration.cell import estimate_cell_transform  # noqa: E402
from calibration.handeye import solve_ax_xb  # noqa: E402
from calibration.opencv_handeye import (  # noqa: E402
    HAND_EYE_METHODS,
    ROBOT_WORLD_METHODS,
    opencv_hand_eye,
    opencv_robot_world,
)
from calibration.robot_world import closed_form_ax_yb, solve_ax_yb  # noqa: E402
from calibration.synthetic import SyntheticCell, pose_error, simulate_cell  # noqa: E402
from solver.se3 import Transform  # noqa: E402

Solver = Callable[[list[Transform], list[Transform]], tuple[Transform, Transform]]


def _with_cell(solve_x: Callable[[list[Transform], list[Transform]], Transform]) -> Solver:
    def run(A: list[Transform], B: list[Transform]) -> tuple[Transform, Transform]:
        X = solve_x(A, B)
        return X, estimate_cell_transform(A, B, X, robust=False).T_base_world

    return run


def solvers() -> dict[str, Solver]:
    out: dict[str, Solver] = {}
    for m in HAND_EYE_METHODS:
        out[f"OpenCV calibrateHandEye {m}"] = _with_cell(lambda A, B, m=m: opencv_hand_eye(A, B, m))
    for m in ROBOT_WORLD_METHODS:
        out[f"OpenCV calibrateRobotWorldHandEye {m}"] = lambda A, B, m=m: opencv_robot_world(A, B, m)
    out["survive-py AX=XB Park-Martin closed form"] = _with_cell(
        lambda A, B: solve_ax_xb(A, B, refine=False, uncertainty=False).T_tool_tracker)
    out["survive-py AX=XB refined, all pairs"] = _with_cell(
        lambda A, B: solve_ax_xb(A, B, uncertainty=False).T_tool_tracker)
    out["survive-py AX=XB refined, consecutive"] = _with_cell(
        lambda A, B: solve_ax_xb(A, B, pairs="consecutive", uncertainty=False).T_tool_tracker)
    out["survive-py AX=YB closed form (Kronecker)"] = lambda A, B: closed_form_ax_yb(A, B)

    def yb(A: list[Transform], B: list[Transform]) -> tuple[Transform, Transform]:
        r = solve_ax_yb(A, B)
        return r.T_tool_tracker, r.T_base_world

    out["survive-py AX=YB refined (default)"] = yb
    return out


def errors(c: SyntheticCell, X: Transform, Y: Transform) -> list[float]:
    ex, ey = pose_error(X, c.T_tool_tracker), pose_error(Y, c.T_base_world)
    return [ex[0] * 1e3, math.degrees(ex[1]), ey[0] * 1e3, math.degrees(ey[1])]


def _versus_best(table: dict[str, list[list[float]]], ours_name: str) -> None:
    """Ratio to the best OpenCV method per column, with 2 standard errors of the paired difference."""
    cv = {k: np.asarray(v) for k, v in table.items() if k.startswith("OpenCV")}
    ours = np.asarray(table[ours_name])
    parts = []
    for k, lbl in enumerate(("X mm", "X deg", "Y mm", "Y deg")):
        best = min(cv, key=lambda name: cv[name][:, k].mean())
        d = ours[:, k] - cv[best][:, k]
        m = cv[best][:, k].mean()
        parts.append(f"{lbl} {ours[:, k].mean() / m:.3f} (+-{2 * d.std(ddof=1) / np.sqrt(len(d)) / m:.3f}, "
                     f"{best.split()[-1]})")
    print(f"{ours_name} / best OpenCV per column: " + "  ".join(parts))


def _uneven(seeds: int, stops: int) -> None:
    from calibration.synthetic import simulate_weighted_cell
    from calibration.uncertainty import NoiseModel

    robot = NoiseModel(math.radians(0.01) / math.sqrt(3), 0.1e-3 / math.sqrt(3))
    table: dict[str, list[list[float]]] = {}
    for seed in range(seeds):
        c = simulate_weighted_cell(stops, 10_000 + seed, robot_noise=robot)
        A, B = c.T_base_tool, c.T_world_tracker
        for m in HAND_EYE_METHODS:
            X = opencv_hand_eye(A, B, m)
            table.setdefault(f"OpenCV calibrateHandEye {m}", []).append(
                errors(c, X, estimate_cell_transform(A, B, X, robust=False).T_base_world))
        for m in ROBOT_WORLD_METHODS:
            table.setdefault(f"OpenCV calibrateRobotWorldHandEye {m}", []).append(errors(c, *opencv_robot_world(A, B, m)))
        r = solve_ax_yb(A, B)
        table.setdefault("survive-py AX=YB equal weights", []).append(errors(c, r.T_tool_tracker, r.T_base_world))
        r = solve_ax_yb(A, B, stop_covariances=c.stop_covariances, robot_noise=robot)
        table.setdefault("survive-py AX=YB weighted (calibrate cell)", []).append(
            errors(c, r.T_tool_tracker, r.T_base_world))
    print(f"\nUneven stops (per-stop covariances, robot 0.1 mm / 0.01 deg), {stops} stops, mean over {seeds} seeds")
    print(f"{'method':<44} {'X mm':>8} {'X deg':>8} {'Y mm':>8} {'Y deg':>8}")
    for name, rows in table.items():
        m = np.mean(rows, axis=0)
        print(f"{name:<44} {m[0]:8.4f} {m[1]:8.5f} {m[2]:8.4f} {m[3]:8.5f}")
    _versus_best(table, "survive-py AX=YB weighted (calibrate cell)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--stops", type=int, default=51)
    args = ap.parse_args()

    table: dict[str, list[list[float]]] = {}
    times: dict[str, list[float]] = {}
    for seed in range(args.seeds):
        c = simulate_cell(n_stops=args.stops, seed=seed)
        for name, solve in solvers().items():
            t0 = time.perf_counter()
            X, Y = solve(c.T_base_tool, c.T_world_tracker)
            times.setdefault(name, []).append(time.perf_counter() - t0)
            table.setdefault(name, []).append(errors(c, X, Y))

    print(f"Hand-eye, {args.stops} stops, per-stop noise 0.3 mm / 0.02 deg RMS, mean over {args.seeds} seeds")
    print(f"{'method':<44} {'X mm':>8} {'X deg':>8} {'Y mm':>8} {'Y deg':>8} {'ms':>7}")
    for name, rows in table.items():
        m = np.mean(rows, axis=0)
        print(f"{name:<44} {m[0]:8.4f} {m[1]:8.5f} {m[2]:8.4f} {m[3]:8.5f} {1e3 * np.mean(times[name]):7.1f}")
    _versus_best(table, "survive-py AX=YB refined (default)")
    _uneven(args.seeds, args.stops)

    print(f"\nAX=XB on few consecutive pairs, mean over {args.seeds} seeds")
    print(f"{'stops (pairs)':<14} {'closed X mm':>12} {'refined X mm':>13} {'closed X deg':>13} {'refined X deg':>14}")
    for n in (4, 6, 8, 10):
        cf, rf = [], []
        for seed in range(args.seeds):
            c = simulate_cell(n_stops=n, seed=1000 + seed)
            r = solve_ax_xb(c.T_base_tool, c.T_world_tracker, pairs="consecutive", uncertainty=False)
            cf.append(pose_error(r.closed_form, c.T_tool_tracker))
            rf.append(pose_error(r.T_tool_tracker, c.T_tool_tracker))
        a, b = np.mean(cf, axis=0), np.mean(rf, axis=0)
        print(f"{n:>3} ({n - 1:>2})      {a[0] * 1e3:12.4f} {b[0] * 1e3:13.4f} {math.degrees(a[1]):13.5f} "
              f"{math.degrees(b[1]):14.5f}")


if __name__ == "__main__":
    main()
