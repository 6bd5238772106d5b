"""``survive-py health [CAPTURE] -o DIR [--decode-only] [--max-seconds S] [--load-stations FILE]``.

Writes ``DIR/health.json`` (per station: hits, flagged share, reflective regions, OOTX status and
repetitions, pose stability over time; per device: hit rate, IMU bias, gravity tilt; ``events``),
``DIR/reflection_map_lhN.png`` per station, ``DIR/sensors.csv`` (per-sensor statistics),
``DIR/hits.csv`` (every hit, as ``track --hits``) and ``DIR/summary.txt`` (also printed on stderr).
Fields: ``docs/health.md`` and :mod:`survive_py.tracking.health_report`.
"""

from __future__ import annotations

import csv
import json
import math
import os
import warnings

import click

from survive_py.commands.common import default_capture, load_stations_or_exit, open_or_exit, require_output_folders
from survive_py.progress import byte_bar


@click.command()
@click.argument("capture", required=False, type=click.Path(dir_okay=False))
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Folder for health.json, the maps and the summary (created if missing; its parent must exist).")
@click.option("--decode-only", is_flag=True,
              help="Decode and classify hits only (no tracking): no poses, pose stability, gravity tilt or "
                   "tracking events; much faster.")
@click.option("--max-seconds", type=float, default=None, help="Stop after this much device time.")
@click.option("--bin-s", type=float, default=1.0, show_default=True, help="Pose stability: bin length (s).")
@click.option("--no-hits-csv", is_flag=True, help="Do not write DIR/hits.csv.")
@click.option("--load-stations", type=click.Path(dir_okay=False),
              help="Start the tracking from a survive-py stations file (as track --load-stations).")
def health(capture, out_dir, decode_only, max_seconds, bin_s, no_hits_csv, load_stations) -> None:
    """Tracking health of CAPTURE: flagged hits and reflection maps per station, OOTX, pose stability,
    per-device IMU bias and gravity tilt, events (lost/regained, station moved)."""
    path = capture or str(default_capture())
    for name, v in (("--max-seconds", max_seconds), ("--bin-s", bin_s)):
        if v is not None and not (v > 0 and math.isfinite(v)):
            raise click.BadParameter(f"must be a positive number, got {v}", param_hint=name)
    require_output_folders(o=out_dir)  # DIR itself is created; its parent must exist
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise click.BadParameter(f"{out_dir} exists and is not a folder", param_hint="-o")
    loaded = load_stations_or_exit(load_stations)
    open_or_exit(path)  # a missing or unreadable capture: one line, exit 2
    from survive_py.tracking.health_report import (
        build_report,
        collect,
        station_maps,
        summary_text,
    )
    from survive_py.tracking.reflection_plot import plot_station_map
    from survive_py.tracking.tracker_pipeline import TrackOptions

    os.makedirs(out_dir, exist_ok=True)
    bar = byte_bar(path, "health")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = collect(path, track=not decode_only, options=TrackOptions(max_seconds=max_seconds),
                           on_progress=lambda n: bar.update(n - bar.n), loaded_stations=loaded)
    finally:
        bar.close()
    maps = station_maps(data.hit_log)
    rep = build_report(data, maps, bin_s=bin_s)
    rep["maps"] = {}
    for L, m in sorted(maps.items()):
        png = os.path.join(out_dir, f"reflection_map_lh{L}.png")
        plot_station_map(m, png)
        rep["maps"][str(L)] = os.path.basename(png)
    with open(os.path.join(out_dir, "health.json"), "w") as f:
        json.dump(rep, f, indent=1, allow_nan=False, default=_json_default)
        f.write("\n")
    with open(os.path.join(out_dir, "sensors.csv"), "w", newline="") as f:
        rows = [{"lighthouse": s["lighthouse"], **sr} for s in rep["stations"] for sr in s["sensors"]]
        if rows:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if not no_hits_csv:
        data.hit_log.write_csv(os.path.join(out_dir, "hits.csv"))
    text = summary_text(rep)
    with open(os.path.join(out_dir, "summary.txt"), "w") as f:
        f.write(text)
    click.echo(text, err=True, nl=False)


def _json_default(o):
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
