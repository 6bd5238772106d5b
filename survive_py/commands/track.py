"""``survive-py track [CAPTURE] [-o poses.csv|poses.jsonl] [--stations stations.json] ...``.

Decodes CAPTURE, solves the base-station geometry (or takes it from a stations file / the
libsurvive ``.json`` companion) and writes one pose per solve and device.  Columns and frames:
``docs/tracking.md`` and :mod:`survive_py.tracking.pose_output`.
"""

from __future__ import annotations

import collections
import json
import math
import sys
import warnings

import click

from solver.geometry import StationMovedWarning, WorldFrameSpec
from solver.pose_solver import PoseSolverOptions
from solver.station_config import companion_json_path
from solver.station_config import save_stations as write_station_file
from survive_py.commands.common import (
    check_live_args,
    default_capture,
    exit_if_nothing_identified,
    live_options,
    load_stations_or_exit,
    open_live_or_exit,
    open_or_exit,
    require_output_folders,
)
from survive_py.progress import byte_bar
from survive_py.sources.errors import CaptureWarning
from survive_py.startup import gc_held
from survive_py.tracking.fusion_estimator import FusionOptions
from survive_py.tracking.geometry_setup import GeometryOptions
from survive_py.tracking.pose_output import PoseWriter, format_for_path
from survive_py.tracking.split_replay import default_workers
from survive_py.tracking.sweep_grouping import TICKS_PER_SECOND, GroupingOptions
from survive_py.tracking.tracker_pipeline import TrackerPipeline, TrackOptions


@click.command()
@click.argument("capture", required=False, type=click.Path(dir_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False, allow_dash=True), default="-",
              help="Poses file: .csv, or .jsonl for JSON lines (default: CSV on stdout).")
@click.option("--format", "fmt", type=click.Choice(["csv", "jsonl"]), default=None,
              help="Override the format told from the output name.")
@click.option("--stations", "stations_out", type=click.Path(dir_okay=False),
              help="Write the base-station poses (T_world_station) as a JSON list.")
@click.option("--save-stations", type=click.Path(dir_okay=False),
              help="Save the stations (calibrations and poses) as a survive-py stations file.")
@click.option("--load-stations", type=click.Path(dir_okay=False),
              help="Start from a survive-py stations file (its world; moved stations are re-solved).")
@click.option("--geometry", type=click.Choice(["auto", "solve", "companion", "file"]), default="auto",
              show_default=True, help="Where the station poses come from: solved from the capture, the "
              "libsurvive .json companion, or --load-stations (auto: the file if given, else solve).")
@click.option("--world", type=click.Choice(["device_start", "first_station", "libsurvive"]),
              default="device_start", show_default=True,
              help="World frame of solved stations (z up from the accelerometer); libsurvive: solved, then "
                   "moved rigidly onto the .json companion's world.")
@click.option("--reference-station", type=int, default=None, help="For --world first_station: its lighthouse.")
@click.option("--height-offset", type=float, default=0.0, show_default=True, help="Added to world z (m).")
@click.option("--window-ms", type=float, default=None,
              help="Solve window (ms): latest sweeps of all stations within it are solved together "
                   "(default: LH1 33.3 = one cycle, LH2 21 = one rotor turn).")
@click.option("--sigma-rad", type=float, default=1e-4, show_default=True, help="Angle noise for weights and gates.")
@click.option("--angles", "angle_source", type=click.Choice(["auto", "decoder", "recording"]), default="auto",
              show_default=True, help="Recordings: our decoder's angles from raw light, or libsurvive's A/B lines.")
@click.option("--no-motion", is_flag=True, help="No constant-velocity motion compensation within a window.")
@click.option("--device", "devices", multiple=True, help="Track only these devices (repeatable).")
@click.option("--ok-only", is_flag=True, help="Write only solves with a valid pose.")
@click.option("--max-seconds", type=float, default=None, help="Stop after this much device time.")
@click.option("--no-companion", is_flag=True, help="Ignore the capture's libsurvive .json companion.")
@click.option("--estimator", type=click.Choice(["fusion", "sweep"]), default="fusion", show_default=True,
              help="fusion: light + IMU factor graph (one pose per keyframe); sweep: one light-only solve per window.")
@click.option("--low-latency", is_flag=True,
              help="fusion: write what a live user sees (each keyframe as first estimated, status filtered, and an "
                   "IMU prediction at every IMU sample, status predicted) instead of the smoothed estimates "
                   "(the default with --live).")
@click.option("--smooth", is_flag=True,
              help="fusion: after the run, one batch smoother (Levenberg-Marquardt) over every factor of the capture, "
                   "started from the fixed-lag estimates (accuracy research; memory grows with the capture).")
@click.option("--lag-ms", type=float, default=None,
              help="fusion: the fixed-lag smoother's lag (default 2500: each keyframe is written once the 2.5 s "
                   "after it are in; 150 with --low-latency).")
@click.option("--keyframe-ms", type=float, default=None, help="fusion: the least time between keyframes (default 10).")
@click.option("--hits", "hits_out", type=click.Path(dir_okay=False),
              help="Write every decoded angle with its classification (ok, reflection, outlier, invalid) as CSV "
                   "(docs/tracking.md); only ok hits are used.")
@click.option("--events", "events_out", type=click.Path(dir_okay=False),
              help="Write the tracking-health events (station_moved, station_stale, ...) as JSON lines "
                   "(default: OUTPUT.events.jsonl beside a poses file, when there are events).")
@click.option("--no-survey", is_flag=True,
              help="Do not solve the stations from every still stop first (a pass over the capture); solve them from "
                   "the first stop instead.")
@click.option("--workers", type=click.IntRange(1, 2), default=None,
              help="Replay: 2 tracks the second half of a capture of 30 s or more in a second process at the same "
                   "time (fusion's smoothed output; the records then differ from one process's by the estimator's "
                   "noise, microns); 1 keeps one process.  Default: 2 on a machine with two cores or more.")
@live_options
def track(capture, output, fmt, stations_out, save_stations, load_stations, geometry, world, reference_station,
          height_offset, window_ms, sigma_rad, angle_source, no_motion, devices, ok_only, max_seconds,
          no_companion, estimator, low_latency, smooth, lag_ms, keyframe_ms, no_survey, workers, live, usb_replay,
          replay_speed, hits_out, events_out) -> None:
    """Track every device of CAPTURE (default: the bundled capture): one pose per keyframe (fusion) or
    per solve window (sweep)."""
    check_live_args(live, usb_replay, replay_speed, capture)
    # live: no survey pass (nothing to read twice); a --usb-replay capture's companions still count
    path = usb_replay if live else (capture or str(default_capture()))
    no_survey = no_survey or live
    require_output_folders(o=output, stations=stations_out, save_stations=save_stations, hits=hits_out,
                           events=events_out)
    if world == "libsurvive" and path is None:
        raise click.ClickException("--world libsurvive aligns to a capture's libsurvive .json companion; live "
                                   "devices have none")
    if world == "libsurvive":
        companion = companion_json_path(path)
        if no_companion or not companion.is_file():
            why = "--no-companion ignores it" if no_companion and companion.is_file() else f"{companion} is missing"
            raise click.ClickException(f"--world libsurvive aligns to the capture's libsurvive .json companion, "
                                       f"and {why}")
    loaded = load_stations_or_exit(load_stations)
    if geometry == "file" and loaded is None:
        raise click.BadParameter("--geometry file needs --load-stations", param_hint="--geometry")
    spec = WorldFrameSpec("first_station" if world == "first_station" else "device_start", reference_station,
                          height_offset)
    for name, v in (("--sigma-rad", sigma_rad), ("--window-ms", window_ms), ("--max-seconds", max_seconds),
                    ("--lag-ms", lag_ms), ("--keyframe-ms", keyframe_ms)):
        if v is not None and not (v > 0 and math.isfinite(v)):
            raise click.BadParameter(f"must be a positive number, got {v}", param_hint=name)
    if low_latency and smooth:
        raise click.BadParameter("--low-latency and --smooth exclude each other", param_hint="--smooth")
    # live: what a live user sees (the smoothed output would come 2.5 s late), unless --smooth is asked for
    low_latency = low_latency or (live and not smooth)
    fkw: dict = {"sigma_rad": sigma_rad,
                 "output": "low_latency" if low_latency else ("batch" if smooth else "smoothed")}
    if lag_ms is not None:
        fkw["lag_s"] = lag_ms / 1e3
    if keyframe_ms is not None:
        fkw["keyframe_s"] = keyframe_ms / 1e3
    try:
        fusion = FusionOptions(**fkw)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--lag-ms") from None
    opts = TrackOptions(
        grouping=GroupingOptions(window_ticks=None if window_ms is None else int(window_ms * TICKS_PER_SECOND / 1e3)),
        solver=PoseSolverOptions(sigma_rad=sigma_rad),
        geometry=GeometryOptions(source=geometry, world=spec, align="libsurvive" if world == "libsurvive" else "none",
                                 sigma_rad=sigma_rad, survey=not no_survey),
        motion_compensation=not no_motion, angle_source=angle_source,
        devices=frozenset(devices) if devices else None, max_seconds=max_seconds,
        use_companion=not no_companion, estimator=estimator, fusion=fusion, log_hits=bool(hits_out))
    if live:
        cap = open_live_or_exit(usb_replay, replay_speed, light=angle_source != "recording")
    else:
        cap = open_or_exit(path, light=angle_source != "recording")
    pipe = TrackerPipeline(opts, path, loaded)
    workers = default_workers() if workers is None else workers
    if not live:
        sbar = byte_bar(cap.path, "survey")
        try:
            with gc_held():  # (the survey's objects then frozen out of the tracking's collections)
                pipe.survey(path, loaded, on_progress=lambda c: sbar.update(c.bytes_read - sbar.n))
        finally:
            sbar.close()
    fmt = fmt or format_for_path(None if output == "-" else output)
    stream = sys.stdout if output == "-" else open(output, "w", newline="")
    writer = PoseWriter(stream, fmt)
    bar = byte_bar(cap.path, "track", enabled=False if live else None)
    counts: collections.Counter = collections.Counter()
    told = 0

    def tell_events() -> None:  # each health event on stderr as it happens, one line
        nonlocal told
        while told < len(pipe.events):
            line = f"survive-py: {pipe.events[told].message()}"
            if hasattr(bar, "write"):  # a tqdm bar on the terminal: the line goes above it
                bar.write(line, file=sys.stderr)
            else:
                click.echo(line, err=True)
            told += 1

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("ignore", CaptureWarning)
        warnings.simplefilter("always", StationMovedWarning)
        try:
            for rec in pipe.run_capture(cap, on_progress=lambda: bar.update(pipe.progress_bytes - bar.n),
                                        workers=workers):
                if told < len(pipe.events):
                    tell_events()
                counts[(rec.device, rec.status)] += 1
                if ok_only and not rec.ok:
                    continue
                writer.write(rec)
        except BrokenPipeError:
            sys.stderr.close()
            return
        except KeyboardInterrupt:  # the way a live run ends
            if not live:
                raise
        finally:
            if live:
                cap.source.close()
            tell_events()
            bar.close()
            if stream is not sys.stdout:
                stream.close()
    events_path = events_out or (None if output == "-" or not pipe.events else output + ".events.jsonl")
    if events_path:
        with open(events_path, "w") as f:
            for ev in pipe.events:
                f.write(json.dumps(ev.as_dict()) + "\n")
    if not live:
        exit_if_nothing_identified(cap)
    if devices:
        seen = set(pipe.devices) | set(cap.devices)
        missing = sorted(set(devices) - seen)
        if missing:
            click.echo(f"survive-py: --device {', '.join(missing)}: no such device in {path or 'the live devices'} "
                       f"(it has {', '.join(sorted(seen)) or 'none'})", err=True)
            sys.exit(1)
    if reference_station is not None and world == "first_station" and reference_station not in pipe.registry.entries:
        where = path or "the live devices"
        click.echo(f"survive-py: --reference-station {reference_station}: no such station in {where} "
                   f"(it has {', '.join(str(k) for k in sorted(pipe.registry.entries)) or 'none'})", err=True)
        sys.exit(1)
    for w in caught:
        if issubclass(w.category, StationMovedWarning):
            click.echo(f"survive-py: warning: {w.message}", err=True)
    if stations_out:
        with open(stations_out, "w") as f:
            json.dump(pipe.registry.stations_list(), f, indent=2)
            f.write("\n")
    if save_stations:
        origin = spec.origin if world != "libsurvive" else "libsurvive"
        write_station_file(save_stations, pipe.registry.station_set(origin, reference_station, height_offset))
    if hits_out:
        pipe.hit_log.write_csv(hits_out)
    hc = pipe.hit_filter.counts()
    if sum(hc.values()):
        click.echo("survive-py: hits: " + ", ".join(f"{k} {v}" for k, v in hc.items()) + " (only ok hits solved)",
                   err=True)
    for k in sorted(pipe.registry.entries):
        e = pipe.registry.entries[k]
        ident = "unknown (no OOTX yet)" if e.station_id is None else e.station_id
        click.echo(f"survive-py: lighthouse {k} id {ident} calibration {e.calibration_source or 'none'} "
                   f"pose {e.pose_source or 'none'}", err=True)
    for dev in sorted({d for d, _ in counts}):
        per = ", ".join(f"{s}={n}" for (d, s), n in sorted(counts.items()) if d == dev)
        click.echo(f"survive-py: {dev}: {per}", err=True)
        est = pipe.devices[dev].estimator if dev in pipe.devices else None
        st = getattr(est, "stats", None)
        if st:
            noise = st.get("imu_noise")
            ntext = (f", IMU noise measured {noise['accel_measured']:.2e} m/s^2/rtHz {noise['gyro_measured']:.2e} "
                     f"rad/s/rtHz" if noise else ", IMU noise: stated defaults (no still stretch)")
            tilt = getattr(est, "gravity_tilt_deg", float("nan"))
            click.echo(f"survive-py: {dev}: fusion: {st['keyframes']} keyframes ({st['imu_only_keyframes']} IMU only), "
                       f"{st['light_factors']} sweeps, {st['hits_gated']} hits gated, "
                       f"{st['resets']} re-initialisations, "
                       f"gravity tilt {'n/a' if tilt != tilt else format(tilt, '.3f') + ' deg'}{ntext}", err=True)
    if pipe.split_note:
        click.echo(f"survive-py: replay on {pipe.split_note}", err=True)
    if cap.fault is not None:
        click.echo(f"survive-py: {cap.fault}; poses up to it were written", err=True)
