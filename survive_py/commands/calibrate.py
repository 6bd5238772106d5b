"""``survive-py calibrate ...``: robot-cell calibration on CSV/JSON pose lists.

Subcommands: ``cell`` (X and Y from a capture and the robot's log, end to end), ``samples`` (robot
stops to visit), ``handeye`` (X = T_tool_tracker and Y = T_base_world), ``evaluate`` (errors over a
lattice, from samples or from a capture), ``grid`` (lattice stops), ``pivot`` (probe tip offset),
``average`` (mean of a stationary pose stream), ``apply`` (stream tracked poses into the cell frame).
Formats, frames and units: docs/calibration.md.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click
import numpy as np

from calibration.averaging import average_poses, robust_average_poses
from calibration.cell import estimate_cell_transform
from calibration.errors import CalibrationError
from calibration.evaluation import (
    evaluate_cell,
    lattice_points,
    lattice_tool_poses,
    plot_error_histogram,
)
from calibration.handeye import solve_ax_xb
from calibration.pose_io import (
    POSE_COLUMNS,
    iter_pose_file,
    pose_from_values,
    pose_to_dict,
    read_calibration,
    read_pose_list,
    read_poses,
    read_samples,
    write_pose_list,
    write_samples,
)
from calibration.probe import pivot_calibration
from calibration.robot_world import solve_ax_yb
from calibration.sample_poses import SphereSampling, generate_sample_poses
from calibration.uncertainty import NoiseModel
from solver.se3 import Transform
from survive_py.commands.common import load_stations_or_exit, require_output_folder


@contextlib.contextmanager
def calibration_errors() -> Iterator[None]:
    """Turn the library's typed errors into one clean CLI error line (exit status 1)."""
    try:
        yield
    except CalibrationError as exc:
        raise click.ClickException(f"{type(exc).__name__}: {exc}") from None


def check_output_file(path: str | None, option: str) -> None:
    """Refuse, before any work, an output file whose folder does not exist (one line, exit 1)."""
    if not path or path == "-":
        return
    require_output_folder(path, option)
    if Path(path).is_dir():
        raise click.ClickException(f"{option} {path}: is a folder, expected a file name")


def prepare_report_dir(path: str, option: str) -> Path:
    """The report folder: made if missing (its parent must exist); refused if it is a file."""
    d = Path(path).expanduser()
    if d.exists() and not d.is_dir():
        raise click.ClickException(f"{option} {path}: is a file, expected a folder for the report")
    if not d.exists():
        if not d.resolve().parent.is_dir():
            raise click.ClickException(f"{option} {path}: the folder {d.resolve().parent} does not exist")
        d.mkdir()
    return d


def _emit_json(doc: Any, output: str | None) -> None:
    text = json.dumps(doc, indent=2)
    if output:
        with open(output, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    else:
        click.echo(text)


def _fmt_pose(T: Transform) -> str:
    d = pose_to_dict(T)
    return (f"t = [{d['x']:+.6f}, {d['y']:+.6f}, {d['z']:+.6f}] m   "
            f"q(wxyz) = [{d['qw']:.6f}, {d['qx']:+.6f}, {d['qy']:+.6f}, {d['qz']:+.6f}]")


@click.group()
def calibrate() -> None:
    """Robot-cell calibration: sample poses, hand-eye (AX=XB, AX=YB), evaluation, probe.

    Poses are metres and w-first unit quaternions; T_a_b maps frame b into frame a. See
    docs/calibration.md for the file formats.
    """


# --- cell: from a capture and the robot's log ---------------------------------------------------------


def _track(capture: str, device: str | None, stations: Any = None) -> Any:
    """The capture's tracked poses (``calibration.tracked_poses``), with progress bars; a file that is
    no capture exits 2 with one line."""
    from calibration.tracked_poses import track_poses
    from survive_py.commands.common import open_or_exit
    from survive_py.progress import byte_bar

    open_or_exit(capture)  # one clear line for a file that is no capture
    bars: dict[str, Any] = {}

    def progress(stage: str, n: int) -> None:
        bar = bars.get(stage)
        if bar is None:
            for b in bars.values():
                b.close()
            bar = bars[stage] = byte_bar(capture, stage)
        bar.update(n - bar.n)

    try:
        return track_poses(capture, device, progress=progress, loaded_stations=stations)
    finally:
        for b in bars.values():
            b.close()


@calibrate.command(short_help="X and Y from a capture and the robot's log, end to end.")
@click.argument("capture", metavar="CAPTURE", type=click.Path(dir_okay=False))
@click.option("--robot-log", required=True, type=click.Path(dir_okay=False),
              help="CSV t_start_s,t_end_s,tool_x,tool_y,tool_z,tool_qw,tool_qx,tool_qy,tool_qz (times may be "
                   "empty: paired in order with the dwells in the tracking).")
@click.option("--method", type=click.Choice(["yb", "xb"]), default="yb", show_default=True,
              help="yb: AX=YB weighted by the stops' covariances and the robot's repeatability; xb: AX=XB on "
                   "motion pairs, then Y averaged over the stops.")
@click.option("--device", help="The tracked device on the flange (default: the one with most poses).")
@click.option("--robot-repeatability-mm", type=float, default=0.02, show_default=True,
              help="The robot's stated position repeatability (RMS, mm).")
@click.option("--robot-repeatability-deg", type=float, default=0.002, show_default=True,
              help="The robot's rotation repeatability (RMS, deg).")
@click.option("--load-stations", type=click.Path(dir_okay=False),
              help="Track in the world of this survive-py stations file (else the stations are solved from CAPTURE).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON (X, Y, residual, stops, ...).")
@click.option("-o", "--output", "report_dir", type=click.Path(file_okay=False),
              help="Report folder: calibration.json, samples.csv, stops.csv, residuals.png, histogram.png, "
                   "stations.json (the world Y refers to).")
def cell(capture: str, robot_log: str, method: str, device: str | None, robot_repeatability_mm: float,
         robot_repeatability_deg: float, load_stations: str | None, as_json: bool, report_dir: str | None) -> None:
    """Calibrate a robot cell from CAPTURE (the tracker on the flange) and the robot's log of its stops.

    Each stop's tracked poses are averaged after a settle margin the data decides; stops whose data
    is missing, moving or unhealthy are left out with the reason; X = T_tool_tracker and
    Y = T_base_world follow with T_base_tool(i) X = Y T_world_tracker(i). Log times are seconds on the
    capture's host clock: a recording's first column, or a pcap's packet time since its first packet.
    """
    from calibration.cell_report import cell_document, write_report
    from calibration.cell_run import calibrate_cell
    from calibration.robot_log import read_robot_log

    for name, v in (("--robot-repeatability-mm", robot_repeatability_mm),
                    ("--robot-repeatability-deg", robot_repeatability_deg)):
        if not (math.isfinite(v) and v >= 0):
            raise click.BadParameter(f"must be a non-negative number, got {v}", param_hint=name)
    out_dir = prepare_report_dir(report_dir, "-o") if report_dir else None
    with calibration_errors():
        log = read_robot_log(robot_log)
        tp = _track(capture, device, load_stations_or_exit(load_stations))
        rob = None
        if robot_repeatability_mm > 0 or robot_repeatability_deg > 0:
            rob = NoiseModel(max(math.radians(robot_repeatability_deg), 1e-9) / math.sqrt(3),
                             max(robot_repeatability_mm * 1e-3, 1e-9) / math.sqrt(3))
        res = calibrate_cell(tp, log, method=method, robot_noise=rob)
    doc = cell_document(res, tp.device, {"mm": robot_repeatability_mm, "deg": robot_repeatability_deg})
    if out_dir is not None:
        write_report(res, doc, out_dir, tp.stations)
    if as_json:
        _emit_json(doc, None)
        return
    used = res.used
    click.echo(f"{res.method} on {len(used)} of {len(res.stops)} stops ({tp.device})")
    click.echo(f"X = T_tool_tracker: {_fmt_pose(res.X)}")
    click.echo(f"Y = T_base_world:   {_fmt_pose(res.Y)}")
    click.echo(f"residual: {res.residual_m * 1e3:.3f} mm RMS position, "
               f"{math.degrees(res.residual_rotation_rad):.4f} deg RMS rotation")
    settle = [s.settle_s for s in used if s.settle_s is not None]
    if settle:
        click.echo(f"settle margin {min(settle):.2f}..{max(settle):.2f} s, {int(np.median([s.samples for s in used]))} "
                   f"poses averaged per stop (median), {sum(s.excluded_hits for s in res.stops)} hits left out "
                   "by the tracking")
    for s in res.stops:
        if not s.used:
            click.echo(f"left out: stop {s.index} (line {s.line}): {s.reason}")
    for m in res.messages:
        click.echo(m)
    if out_dir is not None:
        click.echo(f"report: {out_dir}/")


# --- samples -------------------------------------------------------------------------------------


def _deg_range(v: tuple[float, float]) -> tuple[float, float]:
    return (math.radians(v[0]), math.radians(v[1]))


_DEF = SphereSampling()


@calibrate.command(short_help="Generate robot stops (tool poses) for a hand-eye run.")
@click.option("-n", "--count", default=51, show_default=True, help="Number of robot stops.")
@click.option("--seed", default=0, show_default=True, help="Random seed (same seed, same poses).")
@click.option("--r-m", nargs=2, type=float, default=_DEF.r_range_m, show_default=True,
              help="Radius range about the robot base (m).")
@click.option("--theta-deg", nargs=2, type=float, show_default=True,
              default=tuple(math.degrees(a) for a in _DEF.theta_range_rad), help="Position azimuth range (deg).")
@click.option("--phi-deg", nargs=2, type=float, show_default=True,
              default=tuple(math.degrees(a) for a in _DEF.phi_range_rad), help="Position polar-angle range (deg).")
@click.option("--orientation-theta-deg", nargs=2, type=float, show_default=True,
              default=tuple(math.degrees(a) for a in _DEF.orientation_theta_range_rad),
              help="Azimuth range of the point whose sphere normal gives the orientation (deg).")
@click.option("--orientation-phi-deg", nargs=2, type=float, show_default=True,
              default=tuple(math.degrees(a) for a in _DEF.orientation_phi_range_rad),
              help="Polar-angle range of that point (deg).")
@click.option("--roll-deg", nargs=2, type=float, show_default=True,
              default=tuple(math.degrees(a) for a in _DEF.roll_range_rad), help="Roll about the normal (deg).")
@click.option("--center-m", nargs=3, type=float, default=(0.0, 0.0, 0.0), show_default=True,
              help="Sphere centre in the robot base frame (m).")
@click.option("--inward", is_flag=True, help="Point the tool z axis towards the centre instead of outwards.")
@click.option("-o", "--output", default="-", show_default=True,
              help="Pose list to write (.csv, or .json); '-' prints CSV.")
def samples(count: int, seed: int, r_m: tuple[float, float], theta_deg: tuple[float, float],
            phi_deg: tuple[float, float], orientation_theta_deg: tuple[float, float],
            orientation_phi_deg: tuple[float, float], roll_deg: tuple[float, float],
            center_m: tuple[float, float, float], inward: bool, output: str) -> None:
    """Generate tool poses T_base_tool for a hand-eye run (positions in a spherical volume element,
    orientations from the sphere normal at a second point)."""
    with calibration_errors():
        s = SphereSampling(r_range_m=r_m, theta_range_rad=_deg_range(theta_deg), phi_range_rad=_deg_range(phi_deg),
                           orientation_theta_range_rad=_deg_range(orientation_theta_deg),
                           orientation_phi_range_rad=_deg_range(orientation_phi_deg),
                           roll_range_rad=_deg_range(roll_deg), inward=inward, center_m=center_m)
        write_pose_list(output, generate_sample_poses(count, seed, s), frame="robot base (T_base_tool)")


# --- handeye -------------------------------------------------------------------------------------


def _sigma_doc(cov: Any) -> dict[str, list[float]] | None:
    return None if cov is None else cov.as_dict()


@calibrate.command(short_help="Solve X = T_tool_tracker and Y = T_base_world from samples.")
@click.argument("samples_file", metavar="SAMPLES", type=click.Path(dir_okay=False))
@click.option("--method", type=click.Choice(["yb", "xb"]), default="yb", show_default=True,
              help="yb: AX=YB, X and Y together (maximum likelihood); xb: AX=XB on motion pairs, then Y "
                   "averaged over the stops.")
@click.option("--pairs", type=click.Choice(["all", "consecutive"]), default="all", show_default=True,
              help="Motion pairs for --method xb.")
@click.option("--closed-form", is_flag=True, help="Skip the SE(3) refinement (closed form only).")
@click.option("--sigma-mm", type=float, default=0.3, show_default=True,
              help="Initial per-stop position noise (RMS, mm); re-estimated from the data.")
@click.option("--sigma-deg", type=float, default=0.02, show_default=True,
              help="Initial per-stop rotation noise (RMS, deg); re-estimated from the data.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Also write the JSON to this file.")
def handeye(samples_file: str, method: str, pairs: str, closed_form: bool, sigma_mm: float, sigma_deg: float,
            as_json: bool, output: str | None) -> None:
    """Hand-eye calibration from SAMPLES (CSV/JSON, one row per robot stop: tool pose in the robot
    base frame, averaged tracker pose in the tracking world frame).

    Finds X = T_tool_tracker and Y = T_base_world with T_base_tool(i) X = Y T_world_tracker(i).
    """
    check_output_file(output, "-o")
    with calibration_errors():
        A, B = read_samples(samples_file)
        if not (sigma_mm > 0 and sigma_deg > 0):
            raise click.BadParameter("noise levels must be positive", param_hint="--sigma-mm/--sigma-deg")
        noise = NoiseModel(math.radians(sigma_deg) / math.sqrt(3), sigma_mm * 1e-3 / math.sqrt(3))
        if method == "yb":
            r = solve_ax_yb(A, B, refine=not closed_form, noise=noise)
            X, Y = r.T_tool_tracker, r.T_base_world
            sx, sy = _sigma_doc(r.covariance_X), _sigma_doc(r.covariance_Y)
            extra: dict[str, Any] = {}
        else:
            h = solve_ax_xb(A, B, pairs=pairs, refine=not closed_form, noise=noise)  # type: ignore[arg-type]
            X = h.T_tool_tracker
            cell = estimate_cell_transform(A, B, X)
            Y = cell.T_base_world
            sx, sy = _sigma_doc(h.covariance), None
            extra = {"pairs": pairs, "n_pairs": h.n_pairs, "stops_dropped_from_Y": int((~cell.inliers).sum())}
        ev = evaluate_cell(A, B, X, Y)
    residual = float(np.sqrt(np.mean(np.sum(ev.errors_m**2, axis=1))))
    doc = {
        "X": pose_to_dict(X),
        "Y": pose_to_dict(Y),
        "residual": residual,
        "residual_rotation_rad": float(np.sqrt(np.mean(ev.rotation_errors_rad**2))),
        "frames": {"X": "T_tool_tracker", "Y": "T_base_world"},
        "method": ("AX=YB" if method == "yb" else "AX=XB") + (" closed form" if closed_form else ""),
        "n_stops": len(A),
        "sigma_X": sx,
        "sigma_Y": sy,
        **extra,
    }
    if output:
        _emit_json(doc, output)
    if as_json:
        _emit_json(doc, None)
        return
    click.echo(f"{doc['method']} on {len(A)} stops")
    click.echo(f"X = T_tool_tracker: {_fmt_pose(X)}")
    click.echo(f"Y = T_base_world:   {_fmt_pose(Y)}")
    click.echo(f"residual: {residual * 1e3:.3f} mm RMS position, "
               f"{math.degrees(doc['residual_rotation_rad']):.4f} deg RMS rotation")
    for key, name in (("sigma_X", "X"), ("sigma_Y", "Y")):
        s = doc[key]
        if s:
            click.echo(f"1-sigma {name}: translation [" + ", ".join(f"{v * 1e3:.3f}" for v in s["sigma_translation_m"])
                       + "] mm, rotation [" + ", ".join(f"{math.degrees(v):.4f}" for v in s["sigma_rotation_rad"])
                       + "] deg")


# --- evaluate / grid -----------------------------------------------------------------------------


@calibrate.command(short_help="Per-axis cell errors: measured vs forward kinematics.")
@click.argument("stops_file", metavar="STOPS|CAPTURE", type=click.Path(dir_okay=False))
@click.option("-c", "--calibration", "cal_file", required=True, type=click.Path(dir_okay=False),
              help="JSON from 'calibrate handeye --json' or 'calibrate cell --json'.")
@click.option("--robot-log", type=click.Path(dir_okay=False),
              help="The robot's log of the grid stops: STOPS is then a capture (see 'calibrate cell').")
@click.option("--device", help="With --robot-log: the tracked device (default: the one with most poses).")
@click.option("--load-stations", type=click.Path(dir_okay=False),
              help="With --robot-log: track in the calibration run's world (its report's stations.json).")
@click.option("--plot", type=click.Path(dir_okay=False), help="Write a per-axis error histogram (PNG).")
@click.option("--json", "as_json", is_flag=True, help="Print the statistics as JSON.")
def evaluate(stops_file: str, cal_file: str, robot_log: str | None, device: str | None, load_stations: str | None,
             plot: str | None, as_json: bool) -> None:
    """Compare forward-kinematics tool poses with measured tracker poses at STOPS (same format as the
    hand-eye samples), or at the stops of a capture and its robot log (--robot-log): per-axis error
    (measured - expected, cell frame) mean, std and max, and the histogram (--plot)."""
    check_output_file(plot, "--plot")
    left_out: list[Any] = []
    with calibration_errors():
        X, Y = read_calibration(cal_file)
        if robot_log:
            from calibration.cell_run import stop_pairs
            from calibration.robot_log import read_robot_log

            log = read_robot_log(robot_log)
            tp = _track(stops_file, device, load_stations_or_exit(load_stations))
            stops, _ = stop_pairs(tp, log)
            used = [s for s in stops if s.used]
            left_out = [s for s in stops if not s.used]
            if not used:
                raise click.ClickException(f"{stops_file}: none of the {len(stops)} grid stops is usable: "
                                           + "; ".join(f"line {s.line}: {s.reason}" for s in left_out[:3]))
            A, B = [s.T_base_tool for s in used], [s.tracker for s in used if s.tracker is not None]
        else:
            A, B = read_samples(stops_file)
        ev = evaluate_cell(A, B, X, Y)
    if plot:
        plot_error_histogram(ev, plot)
    if as_json:
        doc = ev.as_dict()
        if robot_log:
            doc["left_out"] = [{"line": s.line, "reason": s.reason} for s in left_out]
        click.echo(json.dumps(doc, indent=2))
        return
    click.echo(f"{len(A)} stops; error = measured - forward kinematics, cell (robot base) frame, mm")
    click.echo("        x        y        z")
    for label, v in (("mean", ev.mean_m), ("std", ev.std_m), ("max|e|", ev.max_abs_m)):
        click.echo(f"{label:<6} " + " ".join(f"{x * 1e3:8.3f}" for x in v))
    click.echo(f"max distance {ev.max_distance_m * 1e3:.3f} mm; rotation mean "
               f"{math.degrees(float(ev.rotation_errors_rad.mean())):.4f} deg")
    for s in left_out:
        click.echo(f"left out: line {s.line}: {s.reason}")


@calibrate.command(short_help="Lattice of evaluation stops (pose list).")
@click.option("--size-m", nargs=3, type=float, default=(1.0, 3.0, 1.0), show_default=True,
              help="Lattice extent along base x, y, z (m).")
@click.option("--counts", nargs=3, type=int, default=(4, 7, 3), show_default=True, help="Points per axis.")
@click.option("--center-m", nargs=3, type=float, default=(0.0, 0.0, 1.0), show_default=True,
              help="Lattice centre in the robot base frame (m).")
@click.option("--quat", nargs=4, type=float, default=(1.0, 0.0, 0.0, 0.0), show_default=True,
              help="Tracker orientation in the base frame (qw qx qy qz).")
@click.option("-c", "--calibration", "cal_file", type=click.Path(dir_okay=False),
              help="With a calibration, the lattice is of tracker positions and the output tool poses "
                   "(T_base_tool = T_base_tracker X^-1); without, of tool poses.")
@click.option("-o", "--output", default="-", show_default=True, help="Pose list to write (.csv or .json).")
def grid(size_m: tuple[float, float, float], counts: tuple[int, int, int], center_m: tuple[float, float, float],
         quat: tuple[float, float, float, float], cal_file: str | None, output: str) -> None:
    """Evaluation stops on a lattice (the paper: 1.0 x 3.0 x 1.0 m at 4 x 7 x 3 points)."""
    with calibration_errors():
        q = np.asarray(quat, dtype=float)
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise click.BadParameter("expected a unit quaternion (qw qx qy qz)", param_hint="--quat")
        X = read_calibration(cal_file)[0] if cal_file else None
        write_pose_list(output, lattice_tool_poses(lattice_points(size_m, counts, center_m), q, X),
                        frame="robot base (T_base_tool)")


# --- probe, averaging, streaming -----------------------------------------------------------------


@calibrate.command(short_help="Probe tip offset by pivot calibration.")
@click.argument("poses_file", metavar="POSES", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Also write the JSON to this file.")
def pivot(poses_file: str, as_json: bool, output: str | None) -> None:
    """Probe tip offset from POSES (T_world_probe, >= 4) rotating about the fixed tip."""
    with calibration_errors():
        res = pivot_calibration(read_pose_list(poses_file))
    doc = {"tip_offset_m": [float(v) for v in res.tip_offset_m], "pivot_point_m": [float(v) for v in res.pivot_point_m],
           "residual_rms_m": res.residual_rms_m, "sigma_tip_m": [float(v) for v in res.sigma_tip_m]}
    if output:
        _emit_json(doc, output)
    if as_json:
        _emit_json(doc, None)
        return
    click.echo("tip offset (probe frame): [" + ", ".join(f"{v * 1e3:.3f}" for v in res.tip_offset_m) + "] mm")
    click.echo("pivot point (world):      [" + ", ".join(f"{v:.6f}" for v in res.pivot_point_m) + "] m")
    click.echo(f"residual {res.residual_rms_m * 1e3:.3f} mm RMS over {len(res.residuals_m)} poses")


@calibrate.command(short_help="Mean pose of a stationary device's samples.")
@click.argument("poses_file", metavar="POSES", type=click.Path(dir_okay=False, allow_dash=True))
@click.option("--robust/--no-robust", default=True, show_default=True, help="Drop outlying samples first.")
@click.option("--tool", nargs=7, type=float, metavar="X Y Z QW QX QY QZ",
              help="The robot's tool pose T_base_tool at this stop: the output is then a hand-eye samples row.")
@click.option("-o", "--output", type=click.Path(dir_okay=False),
              help="Write the mean as a pose list (or, with --tool, hand-eye samples) file.")
@click.option("--append", is_flag=True, help="With -o: add the row to an existing file of the same kind.")
@click.option("--json", "as_json", is_flag=True, help="Print the mean pose as JSON.")
@click.option("--hits", "hits_file", type=click.Path(dir_okay=False, exists=True),
              help="The 'track --hits' file of the run (POSES a track CSV): leave out samples whose window's hits "
                   "were mostly flagged.")
@click.option("--max-flagged-share", type=click.FloatRange(0, 1), default=0.5, show_default=True,
              help="With --hits: a sample is left out when more of its window's hits than this were flagged.")
def average(poses_file: str, robust: bool, tool: tuple[float, ...] | None, output: str | None, append: bool,
            as_json: bool, hits_file: str | None, max_flagged_share: float) -> None:
    """Mean of the poses in POSES (CSV, JSON lines or JSON; e.g. the samples of a stationary tracker
    at one robot stop, as 'survive-py track' writes them). Rows without a pose are skipped and counted."""
    check_output_file(output, "-o")
    if append and not output:
        raise click.BadParameter("needs -o FILE", param_hint="--append")
    screened = None
    with calibration_errors():
        A = pose_from_values(tool, "--tool") if tool else None
        if hits_file:  # flagged hits and windows out (survive_py.tracking.hit_screen)
            from calibration.pose_io import iter_pose_rows
            from survive_py.tracking.hit_screen import screen_pose_samples

            try:
                screened = screen_pose_samples(list(iter_pose_rows(poses_file)), hits_file, max_flagged_share)
            except ValueError as exc:
                raise click.ClickException(str(exc)) from None
            poses, no_pose = screened.poses, 0
        else:
            poses, no_pose = read_poses(poses_file)
        if not poses:
            raise click.ClickException(f"{poses_file}: no pose to average ({no_pose} rows without a pose)")
        if robust:
            r = robust_average_poses(poses)
            T, dropped = r.pose, r.n_dropped
        else:
            T, dropped = average_poses(poses), 0
        if output:
            _write_average(output, T, A, append)
    hx = {} if screened is None else {"flagged_hits": screened.flagged_hits,
                                      "flagged_windows": screened.flagged_windows,
                                      "bad_status": screened.bad_status, "samples_read": screened.samples}
    if as_json:
        doc: dict[str, Any] = {**pose_to_dict(T), "n": len(poses), "dropped": dropped, "rows_without_pose": no_pose,
                               **hx}
        if A is not None:
            doc["tool"] = pose_to_dict(A)
        click.echo(json.dumps(doc))
        return
    click.echo(f"{_fmt_pose(T)}   ({len(poses)} samples, {dropped} dropped, {no_pose} rows without a pose)")
    if screened is not None:
        click.echo(f"left out: {screened.flagged_hits} flagged hits (not solved), {screened.flagged_windows} samples "
                   f"with more than {max_flagged_share:.0%} flagged hits, {screened.bad_status} samples without a "
                   f"light-supported pose (of {screened.samples} read)")


def _write_average(output: str, T: Transform, A: Transform | None, append: bool) -> None:
    """Write (or append) the mean: a pose-list row, or with a tool pose a hand-eye samples row."""
    if append and Path(output).exists() and Path(output).stat().st_size > 0:
        if A is not None:
            tools, trackers = read_samples(output)
            write_samples(output, [*tools, A], [*trackers, T])
        else:
            write_pose_list(output, [*read_pose_list(output), T])
        return
    if A is not None:
        write_samples(output, [A], [T])
    else:
        write_pose_list(output, [T])


@calibrate.command(short_help="Stream tracked poses into the cell frame.")
@click.argument("poses_file", metavar="POSES", type=click.Path(dir_okay=False, allow_dash=True))
@click.option("-c", "--calibration", "cal_file", required=True, type=click.Path(dir_okay=False),
              help="JSON from 'calibrate handeye --json' or 'calibrate cell --json' (its Y = T_base_world is used).")
@click.option("-o", "--output", default="-", type=click.Path(dir_okay=False, allow_dash=True),
              help="File to write (default: stdout); written in full only when the input has been read.")
def apply(poses_file: str, cal_file: str, output: str) -> None:
    """Stream tracked poses T_world_device into the cell frame: T_base_device = Y T_world_device.

    POSES is CSV (x,y,z,qw,qx,qy,qz and any other columns, as 'survive-py track' writes), JSON lines
    (.jsonl, as 'track -o poses.jsonl'; standard input too when it starts with '{') or JSON (.json: a
    list of pose objects or {"poses": [...]}); '-' is stdin. CSV is written as CSV with every column
    kept; JSON lines and JSON as JSON lines, one object per pose with every key kept. Rows without a
    pose (a failed solve: empty pose columns or nulls) are left out and counted on stderr."""
    check_output_file(output, "-o")
    to_stdout = output == "-"
    tmp_path = None
    if to_stdout:
        fh = sys.stdout
    else:
        fd, tmp_path = tempfile.mkstemp(prefix=".apply-", dir=str(Path(output).resolve().parent))
        fh = os.fdopen(fd, "w", newline="", encoding="utf-8")
    written = skipped = 0
    ok = False
    try:
        with calibration_errors():
            _, Y = read_calibration(cal_file)
            writer = None
            for r in iter_pose_file(poses_file):
                if r.pose is None:
                    skipped += 1
                    continue
                d = pose_to_dict(Y @ r.pose)
                if r.format == "csv":
                    if writer is None:
                        writer = csv.DictWriter(fh, fieldnames=list(r.fields), lineterminator="\n")
                        writer.writeheader()
                    writer.writerow({**r.fields, **{k: f"{d[k]:.9f}" for k in POSE_COLUMNS}})
                else:
                    fh.write(json.dumps({**r.fields, **d}) + "\n")
                written += 1
                if to_stdout:
                    fh.flush()  # a pipe sees each row as it comes
        ok = True
    except BrokenPipeError:
        sys.stderr.close()
        return
    finally:
        if not to_stdout:
            fh.close()
            if ok and tmp_path is not None:
                os.replace(tmp_path, output)
            elif tmp_path is not None:
                os.unlink(tmp_path)
    if skipped or not written:
        click.echo(f"survive-py calibrate apply: {written} poses written, {skipped} rows without a pose "
                   "left out", err=True)
