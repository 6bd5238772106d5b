"""``survive-py devices [--json]``: the lighthouse devices connected now (serial, model, codename,
USB id, bus/address, how they are reached)."""

from __future__ import annotations

import json
import sys

import click


@click.command()
@click.option("--json", "as_json", is_flag=True, help="One JSON list (``[]`` when there are none).")
@click.option("--usb-replay", type=click.Path(dir_okay=False),
              help="List the devices of a usbmon CAPTURE as the pyusb replay backend presents them.")
def devices(as_json: bool, usb_replay: str | None) -> None:
    """List the lighthouse devices connected now (serial, model, codename, USB id, how reached)."""
    from survive_py.sources.usb_devices import (
        NoUsbBackendError,
        list_devices,
        usb_backend,
    )

    backend = None
    note = ""
    if usb_replay is not None:
        import os

        from survive_py.sources.usb_replay_backend import ReplayBackend

        if not os.path.isfile(usb_replay):  # as every command says it: one line, exit 2
            click.echo(f"survive-py: {usb_replay}: no such file", err=True)
            sys.exit(2)

        backend = ReplayBackend(usb_replay, host="free")
    else:
        try:
            backend = usb_backend()
        except NoUsbBackendError as exc:
            note = f"{exc}; listing what hidapi sees"
    found = list_devices(backend, use_hidapi=usb_replay is None)
    if note:
        click.echo(f"survive-py: {note}", err=True)
    if as_json:
        click.echo(json.dumps([d.to_dict() for d in found], indent=2))
        return
    if not found:
        click.echo("no lighthouse devices found")
        return
    for d in found:
        where = f"bus {d.bus} address {d.address}" if d.bus else "-"
        click.echo(f"{d.codename:<7} {d.usb_id}  {d.serial or '(no serial)':<16} {d.model}  [{where}; {d.reached}]")
