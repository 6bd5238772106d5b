"""Helpers shared by the subcommands: opening captures with clean errors, the bundled default, the
``--live`` options (docs/live.md).

Kept light (no numpy, no pipeline at import) so that a subcommand pays only for what it runs.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from survive_py.pipeline import Capture

DATA_PACKAGE = "survive_py"
DATA_DIR = "data"
"""The bundled data: ``survive_py/data/`` inside the package, shipped as package data (see
``[tool.setuptools.package-data]``).  In the repository its files are links into ``captures/scenes/``,
the project's capture folder, so there is one copy; a wheel holds the files themselves."""

# the simulator's static LH2 scene: a wired 2018 tracker seen by two stations (truth in captures/scenes/)
DEFAULT_CAPTURE_NAME = "lh2-static.pcap.gz"
DEFAULT_CAPTURE_COMPANIONS = (DEFAULT_CAPTURE_NAME + ".usbdevs",)


def bundled_file(name: str) -> Path:
    """The path of the bundled data file ``name``, found through ``importlib.resources`` (the same
    lookup in a checkout, an editable install and a wheel); a missing file raises
    ``FileNotFoundError`` naming where it was looked for."""
    from importlib import (
        resources,  # here, not at import: ~40 ms that only the default needs
    )

    res = resources.files(DATA_PACKAGE) / DATA_DIR / name
    if not isinstance(res, Path):  # a zipped install: the readers need real files, companions beside
        raise FileNotFoundError(f"the bundled {name} is inside an archive ({res}), not a file")
    if not res.is_file():
        raise FileNotFoundError(f"the bundled {name} is missing (looked for {res})")
    return res.resolve()


def default_capture() -> Path:
    """The bundled default capture (its ``.usbdevs`` beside it)."""
    try:
        path = bundled_file(DEFAULT_CAPTURE_NAME)
        for name in DEFAULT_CAPTURE_COMPANIONS:
            bundled_file(name)
    except FileNotFoundError as exc:
        raise click.ClickException(f"no capture given and {exc}; give a CAPTURE") from None
    return path


def require_output_folders(**paths: str | None) -> None:
    """Output paths must be in folders that exist, checked before any work starts: a missing folder
    is one error line (exit 1), never created and never found out after the run.  Keys are option
    names with ``_`` for ``-`` and a leading ``o`` for ``-o`` (``o="a.csv", stations="s.json"``);
    ``None`` and ``-`` (stdout) pass."""
    for key, path in paths.items():
        require_output_folder(path, "-o" if key == "o" else "--" + key.replace("_", "-"))


def require_output_folder(path: str | None, option: str) -> None:
    """One output path of :func:`require_output_folders`, named by its ``option`` (``-o``, ``--plot``)."""
    if path is None or path == "-":
        return
    parent = os.path.dirname(os.path.abspath(os.path.expanduser(path)))
    if not os.path.isdir(parent):
        raise click.ClickException(f"{option} {path}: the folder {parent} does not exist")


def open_or_exit(path: str, light: bool = True) -> Capture:
    """Open a capture; a file that is no capture exits 2 with one clear line, an unreadable
    ``.usbdevs`` companion 1."""
    from survive_py.pipeline import open_capture
    from survive_py.sources.errors import CompanionFileError, NotACaptureError

    try:
        return open_capture(path, light=light)
    except NotACaptureError as exc:
        click.echo(f"survive-py: {exc}", err=True)
        sys.exit(2)
    except CompanionFileError as exc:
        click.echo(f"survive-py: {exc}", err=True)
        sys.exit(1)


def load_stations_or_exit(path: str | None):
    """``--load-stations FILE`` read (``solver.station_config.load_stations``), None without one; a
    missing file, or one that is not a stations file, ends the command with one line naming it
    (exit 1)."""
    if not path:
        return None
    if not os.path.isfile(path):
        raise click.ClickException(f"--load-stations {path}: no such file")
    from solver.station_config import StationConfigError, load_stations

    try:
        return load_stations(path)
    except (StationConfigError, OSError) as exc:
        raise click.ClickException(f"--load-stations: {exc}") from None


def exit_if_nothing_identified(cap: Capture) -> None:
    """After decoding a usbmon capture of which no device could be named (no ``.usbdevs`` entry,
    no configuration in the data): one line naming the missing companion, exit 1."""
    router = cap.router
    if router is None or not router.unidentified or any(d is not None for d in router.decoders.values()):
        return
    comp = cap.path + ".usbdevs"
    why = "is missing" if not os.path.exists(comp) else "names none of them"
    keys = ", ".join(sorted(router.unidentified))
    click.echo(f"survive-py: {cap.path}: no lighthouse device identified (USB devices {keys}): the .usbdevs "
               f"companion {comp} {why} and the capture holds none of their configurations", err=True)
    sys.exit(1)


# -- live devices: the --live / --usb-replay / --replay-speed options of decode, track and record --------
def live_options(f):
    """Add ``--live``, ``--usb-replay CAPTURE`` and ``--replay-speed X`` to a click command."""
    f = click.option("--replay-speed", type=float, default=0.0, show_default=True,
                     help="With --usb-replay: 1 = the capture's real time, 0 = as fast as it is read.")(f)
    f = click.option("--usb-replay", type=click.Path(dir_okay=False),
                     help="With --live: play CAPTURE (usbmon pcap) back through the pyusb replay backend "
                          "instead of the devices on the bus.")(f)
    f = click.option("--live", is_flag=True, help="Read the lighthouse devices on the USB bus (pyusb; hidapi "
                                                  "where libusb cannot claim them).")(f)
    return f


def check_live_args(live: bool, usb_replay: str | None, replay_speed: float, capture: str | None) -> None:
    """One line on stderr and exit 2 for a contradictory combination."""
    if usb_replay and not live:
        raise click.UsageError("--usb-replay needs --live")
    if live and capture:
        raise click.UsageError(f"--live reads devices, not a file: drop {capture!r} (or use --usb-replay it)")
    if not (replay_speed >= 0 and replay_speed < float("inf")):
        raise click.BadParameter(f"must be >= 0, got {replay_speed}", param_hint="--replay-speed")


def open_live_or_exit(usb_replay: str | None, replay_speed: float, *, light: bool = True, tap=None) -> Capture:
    """A live capture (devices on the bus, or ``usb_replay``); no libusb or a file that is no usbmon
    capture exits 2 with one line."""
    from survive_py.pipeline import CaptureFormat, detect_format, open_live
    from survive_py.sources.errors import NotACaptureError
    from survive_py.sources.usb_devices import NoUsbBackendError

    try:
        if usb_replay is not None and detect_format(usb_replay) is not CaptureFormat.USBMON_PCAP:
            click.echo(f"survive-py: --usb-replay {usb_replay}: a libsurvive recording holds no USB traffic; give "
                       "a usbmon capture", err=True)
            sys.exit(2)
        return open_live(usb_replay=usb_replay, speed=replay_speed, light=light, tap=tap)
    except NotACaptureError as exc:
        click.echo(f"survive-py: {exc}", err=True)
        sys.exit(2)
    except NoUsbBackendError as exc:
        click.echo(f"survive-py: {exc}", err=True)
        sys.exit(2)
