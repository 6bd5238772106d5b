"""survive_py.export.mcap_poses: every pose of a track output is one TFMessage on /tf that reads back
with the mcap library to the same transform; stamps, frames, covariances."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from survive_py.export.mcap_poses import (
    ExportOptions,
    pose_topic,
    ros_covariance,
    write_mcap,
)
from survive_py.tracking.pose_output import PoseWriter
from survive_py.tracking.pose_reader import read_poses
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture
from tests.conftest import REPO, shared_capture


def _track(capture, tmp_path, fmt: str, **kw):
    _pipe, recs = track_capture(capture, TrackOptions(**kw))
    out = tmp_path / f"poses.{fmt}"
    with out.open("w", newline="") as f:
        w = PoseWriter(f, fmt)
        for r in recs:
            w.write(r)
    return out


@pytest.fixture(scope="module")
def static_outputs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    cap = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"
    return _track(cap, tmp, "csv"), _track(cap, tmp, "jsonl"), tmp


class Decoded:
    """One decoded message: channel, schema, log time, the ROS message."""

    def __init__(self, schema, channel, message, ros_msg) -> None:
        self.schema, self.channel, self.log_time_ns, self.ros_msg = schema, channel, message.log_time, ros_msg


def read_ros2_messages(path: str) -> list[Decoded]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [Decoded(*m) for m in reader.iter_decoded_messages(log_time_order=False)]


def _tf_messages(path):
    return [m for m in read_ros2_messages(str(path)) if m.channel.topic == "/tf"]


def test_every_pose_is_one_tfmessage_with_its_transform(static_outputs):
    csv_path, _jsonl, tmp = static_outputs
    rows = list(read_poses(csv_path))
    posed = [r for r in rows if r.T_world_device is not None]
    out = tmp / "poses.mcap"
    summary = write_mcap(rows, out)
    msgs = _tf_messages(out)
    assert len(msgs) == len(posed) == summary.messages["/tf"] > 500
    tc0 = min(r.timecode for r in posed)
    for m, r in zip(msgs, sorted(posed, key=lambda r: r.timecode)):
        assert m.schema.name == "tf2_msgs/msg/TFMessage" and m.schema.encoding == "ros2msg"
        (t,) = m.ros_msg.transforms
        assert t.header.frame_id == "survive_world" and t.child_frame_id == "survive_" + r.device
        got = np.array([t.transform.translation.x, t.transform.translation.y, t.transform.translation.z])
        assert np.abs(got - r.T_world_device.t).max() < 1e-12
        q = r.T_world_device.quat  # w-first
        rq = t.transform.rotation
        assert np.abs(np.array([rq.w, rq.x, rq.y, rq.z]) - q).max() < 1e-12
        ns = (r.timecode - tc0) * 125 // 6  # 48 MHz ticks to ns, each device from its first pose
        assert t.header.stamp.sec * 10**9 + t.header.stamp.nanosec == ns == m.log_time_ns


def test_the_file_is_a_ros2_profile_mcap_with_cdr_messages(static_outputs):
    csv_path, _jsonl, tmp = static_outputs
    out = tmp / "profile.mcap"
    write_mcap(read_poses(csv_path), out, ExportOptions(pose_topics=True, compression="lz4"))
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {"/tf", pose_topic("T20")}
    assert {c.message_encoding for c in channels.values()} == {"cdr"}
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {"tf2_msgs/msg/TFMessage", "geometry_msgs/msg/PoseWithCovarianceStamped"}
    text = schemas["tf2_msgs/msg/TFMessage"].data.decode()
    for dep in ("geometry_msgs/TransformStamped", "std_msgs/Header", "builtin_interfaces/Time",
                "geometry_msgs/Transform", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"):
        assert text.count(f"MSG: {dep}\n") == 1  # each type used, defined once
    stats = summary.statistics  # rosbag2's MCAP storage takes counts, start and duration from it
    assert stats.message_start_time == 0 and stats.message_end_time > 8 * 10**9
    assert stats.message_count == 2 * stats.channel_message_counts[channels["/tf"].id]
    assert stats.channel_message_counts[channels["/tf"].id] == stats.channel_message_counts[
        channels[pose_topic("T20")].id]


def test_pose_covariance_from_csv_blocks_and_from_the_jsonl_tangent_agree(static_outputs):
    csv_path, jsonl_path, _tmp = static_outputs
    csv_rows = [r for r in read_poses(csv_path) if r.cov_position_world is not None]
    json_rows = {(r.device, r.timecode): r for r in read_poses(jsonl_path) if r.cov_tangent is not None}
    assert len(csv_rows) > 50
    for r in csv_rows:
        a = np.array(ros_covariance(r)).reshape(6, 6)
        b = np.array(ros_covariance(json_rows[(r.device, r.timecode)])).reshape(6, 6)
        # the position block is the file's world-axes covariance; both forms give the same blocks
        assert np.allclose(a[0:3, 0:3], r.cov_position_world, rtol=0, atol=1e-15)
        scale = np.abs(b).max()
        assert np.abs(a[0:3, 0:3] - b[0:3, 0:3]).max() <= 1e-6 * scale
        assert np.abs(a[3:6, 3:6] - b[3:6, 3:6]).max() <= 1e-6 * scale
        assert np.all(np.linalg.eigvalsh(b) > -1e-12 * scale)  # a covariance


def test_pose_topic_messages_carry_the_world_frame_and_the_rotated_covariance(static_outputs):
    _csv, jsonl_path, tmp = static_outputs
    rows = [r for r in read_poses(jsonl_path) if r.T_world_device is not None]
    out = tmp / "pose_topics.mcap"
    write_mcap(rows, out, ExportOptions(pose_topics=True, world_frame="map", frame_prefix="tracker/"))
    poses = [m for m in read_ros2_messages(str(out)) if m.channel.topic == pose_topic("T20")]
    tfs = _tf_messages(out)
    assert len(poses) == len(tfs) == len(rows)
    by_tc = sorted(rows, key=lambda r: r.timecode)
    for m, r in zip(poses, by_tc):
        assert m.ros_msg.header.frame_id == "map"
        p = m.ros_msg.pose.pose.position
        assert np.abs(np.array([p.x, p.y, p.z]) - r.T_world_device.t).max() < 1e-12
        assert np.allclose(m.ros_msg.pose.covariance, ros_covariance(r), rtol=0, atol=1e-18)
    assert {t.ros_msg.transforms[0].child_frame_id for t in tfs} == {"tracker/T20"}


def test_several_devices_are_aligned_to_their_first_pose_or_kept_on_their_clocks(tmp_path):
    cap = shared_capture("WM1-wand.pcap.gz")
    path = _track(cap, tmp_path, "csv", max_seconds=4.0)
    rows = [r for r in read_poses(path) if r.T_world_device is not None]
    devices = {r.device for r in rows}
    assert devices == {"HMD", "T20", "WM1"}
    aligned = tmp_path / "aligned.mcap"
    s = write_mcap(rows, aligned, ExportOptions(start_time_s=1_700_000_000.5))
    assert dict(s.poses) == {d: sum(1 for r in rows if r.device == d) for d in devices}
    first: dict = {}
    last = -1
    for m in _tf_messages(aligned):
        t = m.ros_msg.transforms[0]
        ns = t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
        assert ns >= last  # written in stamp order
        last = ns
        first.setdefault(t.child_frame_id, ns)
    assert set(first.values()) == {1_700_000_000_500_000_000}
    raw = tmp_path / "device.mcap"
    write_mcap(rows, raw, ExportOptions(clock="device"))
    tc0 = {d: min(r.timecode for r in rows if r.device == d) for d in devices}
    got = {}
    for m in _tf_messages(raw):
        t = m.ros_msg.transforms[0]
        got.setdefault(t.child_frame_id, t.header.stamp.sec * 10**9 + t.header.stamp.nanosec)
    assert got == {f"survive_{d}": tc0[d] * 125 // 6 for d in devices}


def test_rows_without_a_pose_are_counted_not_written(static_outputs, tmp_path):
    csv_path, _jsonl, _tmp = static_outputs
    text = csv_path.read_text().splitlines()
    header, first = text[0], text[1].split(",")
    failed = first[:2] + [""] * 7 + ["lost"] + [""] * (len(first) - 10)
    bad = first[:2] + ["nope"] + first[3:]
    src = tmp_path / "mixed.csv"
    src.write_text("\n".join([header, ",".join(failed), ",".join(bad), *text[1:]]) + "\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = list(read_poses(src))
    assert any("mixed.csv:3" in str(w.message) for w in caught)  # the bad row, by line
    s = write_mcap(rows, tmp_path / "mixed.mcap")
    assert s.without_pose == 1 and s.messages["/tf"] == len(text) - 1


def test_options_reject_frame_ids_ros_cannot_use():
    for kw in ({"world_frame": ""}, {"world_frame": "/world"}, {"frame_prefix": "a b"}, {"clock": "host"},
               {"compression": "gzip"}, {"start_time_s": -1.0}):
        with pytest.raises(ValueError):
            ExportOptions(**kw)
