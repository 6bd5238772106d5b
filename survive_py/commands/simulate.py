"""``survive-py simulate SCENE -o OUT.pcap.gz [--seed N] [--duration S] [--device tracker-wired|tracker-rf]``:
a synthetic raw USB capture of the scene with its ground truth (``OUT.truth.csv``, ``OUT.truth.json``)."""

from __future__ import annotations

import sys

import click

from survive_py.commands.common import require_output_folders
from survive_py.simulate.scene import DEVICES, SceneError, load_scene
from survive_py.simulate.truth import truth_paths


@click.command()
@click.argument("scene", type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False),
              help="Capture to write (OUT.pcap.gz; OUT.pcap.gz.usbdevs and OUT.truth.* beside it).")
@click.option("--seed", type=int, default=None, help="Random seed (default: the scene's).")
@click.option("--duration", type=float, default=None, help="Capture length in seconds (default: the scene's).")
@click.option("--device", type=click.Choice(DEVICES), default=None, help="Device to simulate (default: the scene's).")
@click.option("--noise-free", is_flag=True, help="No timing noise, IMU noise or bias (for round-trip checks).")
def simulate(scene: str, output: str, seed: int | None, duration: float | None, device: str | None,
             noise_free: bool) -> None:
    """Simulate SCENE (a TOML file, see docs/simulator.md) into a usbmon capture with ground truth."""
    require_output_folders(o=output)
    from dataclasses import replace

    from survive_py.simulate.engine import simulate as run

    try:
        sc = load_scene(scene, seed).with_overrides(duration_s=duration, device_kind=device)
    except SceneError as exc:
        click.echo(f"survive-py simulate: {exc}", err=True)
        sys.exit(2)
    if noise_free:
        sc = replace(sc, noise=False)
    try:
        res = run(sc, output)
    except SceneError as exc:  # e.g. a device model that cannot be read
        click.echo(f"survive-py simulate: {exc}", err=True)
        sys.exit(2)
    csv_path, json_path = truth_paths(output)
    n_hits = len(res.rows)
    click.echo(f"wrote {output} ({len(res.writer)} USB records, {len(res.imu_ticks)} IMU samples, "
               f"{n_hits} light events), {csv_path.name}, {json_path.name}")
