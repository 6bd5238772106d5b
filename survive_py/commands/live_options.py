"""The ``--live`` / ``--usb-replay`` / ``--replay-speed`` options that ``decode``, ``track`` and
``record`` share, and opening a live capture with clean one-line errors."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from survive_py.pipeline import Capture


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
