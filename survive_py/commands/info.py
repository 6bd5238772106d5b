"""``survive-py info CAPTURE [--json]``: devices, duration, event counts, faults, base stations."""

from __future__ import annotations

import json

import click

from survive_py.commands.common import (
    default_capture,
    exit_if_nothing_identified,
    open_or_exit,
)
from survive_py.progress import byte_bar


def _print_text(s: dict) -> None:
    click.echo(f"{s['file']}  ({s['format']}, {s['duration_s']:.2f} s, {s['events']} events)")
    for d in s["devices"]:
        ident = " ".join(x for x in (d.get("serial", ""), d.get("model", "")) if x)
        usb = f" [{d['usb_id']}]" if "usb_id" in d else ""
        click.echo(f"  {d['device']:<5}{usb} {ident}"
                   + (f"  sensors={d['sensor_count']}" if "sensor_count" in d else "")
                   + (f"  {d['generation']}" if "generation" in d else ""))
        counts = ", ".join(f"{k}={v}" for k, v in d["counts"].items())
        click.echo(f"        {counts or 'no events'}")
        if d.get("skipped"):
            click.echo("        skipped: " + ", ".join(f"{k}={v}" for k, v in d["skipped"].items()))
    for b in s["base_stations"]:
        cal = (f"calibration from OOTX via {', '.join(b['decoded_by'])}" if b.get("calibration")
               else "no calibration yet")
        if b.get("conflicting"):
            cal += f"; {', '.join(b['conflicting'])} decoded another"
        ident = f"id {b['id']}" if b.get("id") is not None else "id unknown"
        where = f"channel {b['channel']}" if b.get("gen") == 2 else f"lighthouse {b.get('lighthouse')}"
        click.echo(f"  base station LH{b.get('gen')} {where} ({ident}, {cal}), seen by {', '.join(b['seen_by'])}")
    if s["other_records"]:
        click.echo("  other records: " + ", ".join(f"{k} ({sum(v.values())})" for k, v in s["other_records"].items()))
    if s["truncated"]:
        f = s["fault"]
        click.echo(f"  TRUNCATED: {f['reason']} at byte {f['offset']} (file byte {f['file_offset']}); "
                   "everything before it was decoded")
    if s["warnings"]:
        click.echo("  warnings: " + ", ".join(f"{k}={v}" for k, v in s["warnings"].items()))
        shown = s.get("first_warnings", [])
        for text in shown:
            click.echo(f"    {text}")
        rest = sum(s["warnings"].values()) - len(shown)
        if rest > 0:
            click.echo(f"    ... and {rest} more (info --json lists the first {len(shown)})")


@click.command()
@click.argument("capture", required=False, type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--no-light", is_flag=True, help="Skip light decoding (angles, OOTX).")
def info(capture: str | None, as_json: bool, no_light: bool) -> None:
    """Summarise CAPTURE (usbmon pcap[.gz] or libsurvive .rec[.gz]; default: the bundled capture)."""
    cap = open_or_exit(capture or str(default_capture()), light=not no_light)
    from survive_py.capture_summary import capture_summary

    bar = byte_bar(cap.path, "info")
    s = capture_summary(cap, on_progress=lambda nbytes: bar.update(nbytes - bar.n))
    bar.close()
    exit_if_nothing_identified(cap)
    if as_json:
        click.echo(json.dumps(s, indent=2))
    else:
        _print_text(s)
