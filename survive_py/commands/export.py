"""``survive-py export POSES -o OUT.mcap``: the poses of ``survive-py track`` (CSV or JSON lines) as a
ROS 2 MCAP: ``tf2_msgs/msg/TFMessage`` on ``/tf``, one transform per pose, world to device frame;
optionally ``geometry_msgs/msg/PoseWithCovarianceStamped`` per device.  Frames, topics and stamps:
``docs/export.md`` and :mod:`survive_py.export.mcap_poses`.
"""

from __future__ import annotations

import os
import warnings

import click

from survive_py.commands.common import require_output_folders


@click.command()
@click.argument("poses", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="The MCAP file to write.")
@click.option("--world-frame", default="survive_world", show_default=True, help="header.frame_id of every message.")
@click.option("--frame-prefix", default="survive_", show_default=True,
              help="child_frame_id is this prefix and the device codename (survive_T20).")
@click.option("--pose-topics", is_flag=True,
              help="Also write geometry_msgs/msg/PoseWithCovarianceStamped on /survive/<device>/pose.")
@click.option("--clock", type=click.Choice(["aligned", "device"]), default="aligned", show_default=True,
              help="aligned: each device's first pose at --start-time; device: the device clocks as they are.")
@click.option("--start-time", type=float, default=0.0, show_default=True,
              help="Seconds added to every stamp (e.g. the UNIX time of the recording).")
@click.option("--compression", type=click.Choice(["zstd", "lz4", "none"]), default="zstd", show_default=True,
              help="MCAP chunk compression.")
def export(poses, output, world_frame, frame_prefix, pose_topics, clock, start_time, compression) -> None:
    """Write the poses of POSES (survive-py track's CSV or JSONL) as a ROS 2 MCAP: /tf (TFMessage), one
    transform per pose."""
    from survive_py.export.mcap_poses import ExportOptions, write_mcap
    from survive_py.progress import byte_bar
    from survive_py.tracking.pose_reader import (
        PoseFileError,
        PoseFileWarning,
        read_poses,
    )

    if not os.path.isfile(poses):
        raise click.ClickException(f"{poses}: no such file")
    require_output_folders(o=output)
    try:
        opts = ExportOptions(world_frame=world_frame, frame_prefix=frame_prefix, pose_topics=pose_topics, clock=clock,
                             start_time_s=start_time, compression=compression)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PoseFileWarning)
        try:
            rows = list(read_poses(poses))
        except PoseFileError as exc:
            raise click.ClickException(str(exc)) from None
    bad = [w for w in caught if issubclass(w.category, PoseFileWarning)]
    for w in bad[:5]:
        click.echo(f"survive-py: warning: {w.message}", err=True)
    if len(bad) > 5:
        click.echo(f"survive-py: warning: {len(bad) - 5} more rows left out", err=True)
    bar = byte_bar(poses, "export")
    step = max(1, os.path.getsize(poses) // max(1, len(rows)))
    try:
        summary = write_mcap(rows, output, opts, on_row=lambda: bar.update(step))
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    finally:
        bar.close()
    if not summary.poses:
        click.echo(f"survive-py: warning: {poses} holds no pose ({summary.without_pose} rows without one); "
                   f"{output} has no messages", err=True)
        return
    per = ", ".join(f"{d}={n}" for d, n in sorted(summary.poses.items()))
    click.echo(f"survive-py: {output}: {sum(summary.messages.values())} messages ({per} poses; "
               f"{summary.without_pose} rows without a pose left out)", err=True)
