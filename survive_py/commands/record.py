"""``survive-py record --live [--usb-replay CAPTURE] -o OUT.pcap.gz``: record the devices' USB
traffic as a usbmon capture (and its ``.usbdevs``) that replays to the same events.  Crash-safe:
after a kill the file is readable up to at most the last 50 ms (``usbmon_recorder``)."""

from __future__ import annotations

import sys
import time
import warnings

import click

from survive_py.commands.common import (
    check_live_args,
    live_options,
    open_live_or_exit,
    require_output_folders,
)


@click.command()
@live_options
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="The capture to write (.pcap.gz); its .usbdevs is written beside it.")
@click.option("--max-seconds", type=float, default=None, help="Stop after this many seconds (host clock).")
def record(live: bool, usb_replay: str | None, replay_speed: float, output: str, max_seconds: float | None) -> None:
    """Record live devices' USB traffic as a usbmon capture (.pcap.gz with its .usbdevs)."""
    if not live:
        raise click.UsageError("record reads devices: give --live (with --usb-replay CAPTURE to replay one)")
    check_live_args(live, usb_replay, replay_speed, None)
    if max_seconds is not None and not max_seconds > 0:
        raise click.BadParameter(f"must be a positive number, got {max_seconds}", param_hint="--max-seconds")
    require_output_folders(o=output)
    from survive_py.sources.usb_errors import LiveDeviceWarning
    from survive_py.sources.usbmon_recorder import UsbmonRecorder

    rec = UsbmonRecorder(output)
    known: set[str] = set()

    def tap(frames) -> None:
        for d in cap.source.devices():
            if d.key not in known:
                known.add(d.key)
                rec.add_device(d.vid, d.pid, d.bus, d.address, d.codename)
        rec.write_many(frames)

    cap = open_live_or_exit(usb_replay, replay_speed, light=False, tap=tap)
    t0 = time.monotonic()
    n_events = 0
    interrupted = False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LiveDeviceWarning)
        try:
            for cols, objs in cap.batches():  # decoded so that LH2 devices are switched to raw1
                n_events += sum(len(c) for c in cols) + len(objs)
                if max_seconds is not None and time.monotonic() - t0 >= max_seconds:
                    break
        except KeyboardInterrupt:
            interrupted = True
        finally:
            cap.source.close()
            rec.close()
    for w in cap.source.warnings[:10]:
        click.echo(f"survive-py: {w}", err=True)
    names = ", ".join(sorted(cap.devices)) or "none"
    click.echo(f"survive-py: recorded {rec.frames} transfers of {len(known)} devices ({names}), {n_events} events, "
               f"to {output}{' (interrupted)' if interrupted else ''}", err=True)
    if not known:
        click.echo("survive-py: no lighthouse device was found", err=True)
        sys.exit(1)
