"""``survive-py decode CAPTURE [--format jsonl|csv] [--kinds imu,pulse,...]``: stream events."""

from __future__ import annotations

import csv
import json
import sys
import warnings

import click

from survive_py.commands.common import (
    check_live_args,
    default_capture,
    exit_if_nothing_identified,
    live_options,
    open_live_or_exit,
    open_or_exit,
    require_output_folders,
)
from survive_py.event_format import all_event_kinds, csv_columns, csv_row, event_to_dict
from survive_py.progress import byte_bar
from survive_py.sources.errors import CaptureWarning

KNOWN_KINDS = list(all_event_kinds())


@click.command()
@click.argument("capture", required=False, type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["jsonl", "csv"]), default="jsonl", show_default=True)
@click.option("--kinds", default="", help="Comma-separated event kinds to keep (default: all). Known: "
              + ", ".join(KNOWN_KINDS))
@click.option("-o", "--output", "output_path", type=click.Path(dir_okay=False, allow_dash=True), default="-",
              help="Output file (default: stdout).")
@click.option("--no-light", is_flag=True, help="Skip light decoding (angles, OOTX).")
@live_options
def decode(capture: str | None, fmt: str, kinds: str, output_path: str, no_light: bool, live: bool,
           usb_replay: str | None, replay_speed: float) -> None:
    """Decode CAPTURE into one event per line (JSON objects, or CSV: one header of the union of the kinds' columns)."""
    check_live_args(live, usb_replay, replay_speed, capture)
    want = [k.strip() for k in kinds.split(",") if k.strip()] or None
    if want:
        unknown = [k for k in want if k not in KNOWN_KINDS]
        if unknown:
            raise click.BadParameter(f"unknown kinds {unknown}; known: {', '.join(KNOWN_KINDS)}", param_hint="--kinds")
    require_output_folders(o=output_path)
    if live:
        cap = open_live_or_exit(usb_replay, replay_speed, light=not no_light)
    else:
        cap = open_or_exit(capture or str(default_capture()), light=not no_light)
    output = click.open_file(output_path, "w")
    bar = byte_bar(cap.path, "decode", enabled=False if live else None)
    writer = csv.writer(output) if fmt == "csv" else None
    columns = csv_columns(want or KNOWN_KINDS)
    if writer is not None:
        writer.writerow(columns)
    n = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CaptureWarning)
        try:
            for ev in cap.events(want):
                d = event_to_dict(ev)
                if writer is None:
                    output.write(json.dumps(d, separators=(", ", ": ")) + "\n")
                else:
                    writer.writerow(csv_row(d, columns))
                n += 1
                if n & 0x3FFF == 0:
                    bar.update(cap.bytes_read - bar.n)
        except BrokenPipeError:  # e.g. piped into head
            sys.stderr.close()
            return
        except KeyboardInterrupt:  # the way a live decode ends
            if not live:
                raise
        finally:
            if live:
                cap.source.close()
    bar.close()
    if not live:
        exit_if_nothing_identified(cap)
    if cap.fault is not None:
        click.echo(f"survive-py: {cap.fault}; {n} events before it were written", err=True)
    for w in cap.first_warnings[:5]:
        click.echo(f"survive-py: warning: {w}", err=True)
    if sum(cap.warnings.values()) > 5:
        click.echo(f"survive-py: {sum(cap.warnings.values())} warnings in all: {dict(cap.warnings)}", err=True)
