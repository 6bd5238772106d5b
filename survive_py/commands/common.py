"""Helpers shared by the subcommands: opening captures with clean errors, the bundled default."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from survive_py.pipeline import Capture, open_capture
from survive_py.sources.errors import NotACaptureError

BUNDLED_DIR = Path(__file__).resolve().parents[2] / "captures"
# the simulator's static LH2 scene: a wired 2018 tracker seen by two stations, truth beside it
DEFAULT_CAPTURE = BUNDLED_DIR / "scenes" / "lh2-static.pcap.gz"


def default_capture() -> Path:
    if DEFAULT_CAPTURE.exists():
        return DEFAULT_CAPTURE
    raise click.ClickException(f"no capture given and the bundled default {DEFAULT_CAPTURE} is missing")


def open_or_exit(path: str, light: bool = True) -> Capture:
    """Open a capture; a file that is no capture exits 2 with one clear line."""
    try:
        return open_capture(path, light=light)
    except NotACaptureError as exc:
        click.echo(f"survive-py: {exc}", err=True)
        sys.exit(2)
