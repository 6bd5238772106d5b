"""``survive-py scene SCENE.json -o cell.sdf``: obstacles from probed points, exported as SDFormat."""

from __future__ import annotations

import click

from survive_py.commands.common import require_output_folders


@click.command(short_help="Build cell obstacles from probed points and write them as SDF.")
@click.argument("scene_file", metavar="SCENE", type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="SDF file to write.")
@click.option("-c", "--calibration", "cal_file", type=click.Path(dir_okay=False),
              help="JSON from 'calibrate handeye --json': maps tracking-frame points into the cell.")
@click.option("--probe", "probe_file", type=click.Path(dir_okay=False),
              help="JSON from 'calibrate pivot --json': the probe tip offset for \"probe_poses\".")
@click.option("--model-only", is_flag=True, help="Write a bare <model> (a Gazebo model.sdf) instead of a world.")
@click.option("--ground-plane", is_flag=True, help="Add a ground plane to the world.")
@click.option("--world-name", default="cell", show_default=True, help="Name of the SDF world.")
def scene(scene_file: str, output: str, cal_file: str | None, probe_file: str | None, model_only: bool,
          ground_plane: bool, world_name: str) -> None:
    """Read SCENE (JSON: boxes from 4 points, planes from 3, spheres, cylinders, points; see
    docs/calibration.md), build the obstacles in the cell (robot base) frame and write an SDFormat
    world (or model) with collision and visual geometry for Gazebo."""
    require_output_folders(o=output)
    # here, not at import: SciPy's optimiser and the calibration stack load only when the command runs
    from calibration.pose_io import read_calibration
    from calibration.scene_spec import load_scene, read_tip_offset
    from calibration.sdf import write_sdf
    from survive_py.commands.calibrate import calibration_errors

    with calibration_errors():
        Y = read_calibration(cal_file)[1] if cal_file else None
        tip = read_tip_offset(probe_file) if probe_file else None
        sc = load_scene(scene_file, T_base_world=Y, tip_offset_m=tip)
        try:
            write_sdf(output, sc.obstacles, model_name=sc.name, world=not model_only, world_name=world_name,
                      ground_plane=ground_plane)
        except ValueError as exc:
            raise click.ClickException(str(exc)) from None
    click.echo(f"wrote {len(sc.obstacles)} obstacle(s) to {output}", err=True)
