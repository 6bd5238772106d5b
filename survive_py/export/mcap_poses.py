"""Tracked poses to a ROS 2 MCAP file (``docs/export.md``).

* ``/tf`` (``tf2_msgs/msg/TFMessage``): one message per pose, holding one transform from the world
  frame (``header.frame_id`` = :attr:`ExportOptions.world_frame`, default ``survive_world``) to the
  device frame (``child_frame_id`` = :attr:`ExportOptions.frame_prefix` + codename, default
  ``survive_T20``...).  The world is the tracking world (z up, metres: ROS's REP 103 convention), the
  device frame its ``modelPoints`` frame, as in the pose file.
* with ``pose_topics``: ``/survive/<codename>/pose`` (``geometry_msgs/msg/PoseWithCovarianceStamped``)
  per device, in the world frame.  Its covariance is row-major over ``x, y, z`` (m^2, world axes)
  and rotations about the world ``x, y, z`` axes (rad^2): from the JSONL file's full ``cov_tangent``
  when it is there, else from the CSV's two blocks (cross terms zero); all zero when the row has no
  covariance (IMU predictions).
* **Time.**  A pose's stamp (``header.stamp`` and the MCAP log time, ns) is its device time
  (48 MHz ticks) in seconds, plus ``start_time_s``.  Each device has its own clock: with
  ``clock="aligned"`` (the default) each device's first pose is put at ``start_time_s``; with
  ``clock="device"`` the device clock is used as it is.  Messages are written in stamp order.

Schemas are ``ros2msg`` (:mod:`survive_py.export.ros2_msgs`), messages CDR, the profile ``ros2``:
what ``ros2 bag`` and Foxglove read.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from solver.units import TICKS_PER_SECOND
from survive_py.export.ros2_msgs import concatenated_definition, schema_name
from survive_py.tracking.pose_reader import PoseRow

TF_TOPIC = "/tf"
COMPRESSIONS = ("zstd", "lz4", "none")


@dataclass(frozen=True)
class ExportOptions:
    world_frame: str = "survive_world"
    frame_prefix: str = "survive_"
    pose_topics: bool = False
    clock: Literal["aligned", "device"] = "aligned"
    start_time_s: float = 0.0
    compression: str = "zstd"

    def __post_init__(self) -> None:
        v = self.world_frame
        if not v or v.startswith("/") or any(c.isspace() for c in v):
            raise ValueError(f"world frame {v!r}: a ROS frame id is not empty, has no spaces and no leading '/'")
        if self.frame_prefix.startswith("/") or any(c.isspace() for c in self.frame_prefix):
            raise ValueError(f"frame_prefix {self.frame_prefix!r}: no spaces and no leading '/'")
        if self.clock not in ("aligned", "device"):
            raise ValueError(f"clock must be aligned or device, got {self.clock!r}")
        if not (self.start_time_s >= 0) or self.start_time_s > 2**31:
            raise ValueError(f"start_time_s must be between 0 and 2^31 s, got {self.start_time_s!r}")
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {self.compression!r}")


@dataclass
class ExportSummary:
    """What was written: messages per topic, poses per device, rows without a pose left out."""

    messages: Counter = field(default_factory=Counter)
    poses: Counter = field(default_factory=Counter)
    without_pose: int = 0
    first_stamp_ns: int | None = None
    last_stamp_ns: int | None = None


def device_frame(options: ExportOptions, device: str) -> str:
    return options.frame_prefix + device


def pose_topic(device: str) -> str:
    return f"/survive/{device}/pose"


def ros_covariance(row: PoseRow) -> list[float]:
    """The row's covariance as ROS's row-major 6x6 over ``[x, y, z, rot x, rot y, rot z]``, world
    axes (see the module docstring)."""
    T = row.T_world_device
    if T is None:
        raise ValueError(f"line {row.line}: a row without a pose has no covariance to export")
    R = T.R
    C = np.zeros((6, 6))
    if row.cov_tangent is not None:  # [omega_body, v_body] -> [p_world, theta_world]
        J = np.zeros((6, 6))
        J[0:3, 3:6] = R
        J[3:6, 0:3] = R
        C = J @ row.cov_tangent @ J.T
    else:
        if row.cov_position_world is not None:
            C[0:3, 0:3] = row.cov_position_world
        if row.cov_rotation_body is not None:
            C[3:6, 3:6] = R @ row.cov_rotation_body @ R.T
    C = 0.5 * (C + C.T)
    return [float(v) for v in C.reshape(-1)]


def _stamps(rows: list[PoseRow], options: ExportOptions) -> np.ndarray:
    """Each row's stamp, integer ns."""
    tc = np.array([r.timecode for r in rows], dtype=np.int64)
    if options.clock == "aligned":
        first: dict[str, int] = {}
        for r in rows:
            first[r.device] = min(first.get(r.device, r.timecode), r.timecode)
        tc = tc - np.array([first[r.device] for r in rows], dtype=np.int64)
    # ticks to ns exactly in integers: 1 tick = 125/6 ns
    ns = (tc * 125) // 6
    return ns + int(round(options.start_time_s * 1e9))


def _time(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def write_mcap(rows: Iterable[PoseRow], out: str | os.PathLike[str], options: ExportOptions = ExportOptions(),
               on_row=None) -> ExportSummary:
    """Write every row with a pose to ``out`` (see the module docstring); returns what was written.
    ``on_row()`` is called once per row written (progress)."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    summary = ExportSummary()
    posed = []
    for r in rows:
        if r.T_world_device is None:
            summary.without_pose += 1
        else:
            posed.append(r)
    stamps = _stamps(posed, options) if posed else np.zeros(0, np.int64)
    if np.any(stamps < 0) or np.any(stamps >= 2**63):
        raise ValueError("a stamp falls outside the ROS time range; give a --start-time")
    order = np.argsort(stamps, kind="stable")
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[options.compression]
    with open(out, "wb") as f:
        w = Writer(f, compression=comp)
        tf_schema = w.register_msgdef(schema_name("tf2_msgs/TFMessage"), concatenated_definition("tf2_msgs/TFMessage"))
        pose_schema = None
        if options.pose_topics:
            pose_schema = w.register_msgdef(schema_name("geometry_msgs/PoseWithCovarianceStamped"),
                                            concatenated_definition("geometry_msgs/PoseWithCovarianceStamped"))
        seq: Counter = Counter()
        for k in order:
            r = posed[int(k)]
            ns = int(stamps[k])
            T = r.T_world_device
            assert T is not None  # only posed rows are kept
            qw, qx, qy, qz = (float(v) for v in T.quat)
            header = {"stamp": _time(ns), "frame_id": options.world_frame}
            x, y, z = (float(v) for v in T.t)
            tf = {"transforms": [{"header": header, "child_frame_id": device_frame(options, r.device),
                                  "transform": {"translation": {"x": x, "y": y, "z": z},
                                                "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}}]}
            w.write_message(TF_TOPIC, tf_schema, tf, log_time=ns, publish_time=ns, sequence=seq[TF_TOPIC])
            seq[TF_TOPIC] += 1
            summary.messages[TF_TOPIC] += 1
            if pose_schema is not None:
                topic = pose_topic(r.device)
                msg = {"header": header, "pose": {"pose": {"position": {"x": x, "y": y, "z": z},
                                                            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}},
                                                   "covariance": ros_covariance(r)}}
                w.write_message(topic, pose_schema, msg, log_time=ns, publish_time=ns, sequence=seq[topic])
                seq[topic] += 1
                summary.messages[topic] += 1
            summary.poses[r.device] += 1
            if summary.first_stamp_ns is None:
                summary.first_stamp_ns = ns
            summary.last_stamp_ns = ns
            if on_row is not None:
                on_row()
        w.finish()
    return summary
