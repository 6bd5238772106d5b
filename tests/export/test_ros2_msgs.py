"""survive_py.export.ros2_msgs: the concatenated ROS 2 definitions parse, and encode and decode the
messages survive-py writes."""

from __future__ import annotations

from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

from survive_py.export.ros2_msgs import (
    DEFINITIONS,
    SEPARATOR,
    concatenated_definition,
    schema_name,
)


def test_schema_names_are_ros2_type_names():
    assert schema_name("tf2_msgs/TFMessage") == "tf2_msgs/msg/TFMessage"
    assert schema_name("geometry_msgs/PoseWithCovarianceStamped") == "geometry_msgs/msg/PoseWithCovarianceStamped"


def test_concatenation_lists_every_used_type_once_after_the_message():
    text = concatenated_definition("tf2_msgs/TFMessage")
    assert text.startswith(DEFINITIONS["tf2_msgs/TFMessage"])
    blocks = text.split(SEPARATOR + "\n")
    names = [b.splitlines()[0][len("MSG: "):] for b in blocks[1:]]
    assert sorted(names) == sorted({"geometry_msgs/TransformStamped", "std_msgs/Header", "builtin_interfaces/Time",
                                    "geometry_msgs/Transform", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"})


def test_a_tfmessage_round_trips_through_cdr():
    name = schema_name("tf2_msgs/TFMessage")
    text = concatenated_definition("tf2_msgs/TFMessage")
    msg = {"transforms": [{"header": {"stamp": {"sec": 12, "nanosec": 345}, "frame_id": "survive_world"},
                           "child_frame_id": "survive_T20",
                           "transform": {"translation": {"x": 1.5, "y": -2.0, "z": 0.25},
                                         "rotation": {"x": 0.0, "y": 0.6, "z": 0.0, "w": 0.8}}}]}
    data = serialize_dynamic(name, text)[name](msg)
    back = generate_dynamic(name, text)[name](data)
    (t,) = back.transforms
    assert (t.header.stamp.sec, t.header.stamp.nanosec, t.header.frame_id, t.child_frame_id) == (
        12, 345, "survive_world", "survive_T20")
    assert (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z) == (1.5, -2.0, 0.25)
    assert (t.transform.rotation.y, t.transform.rotation.w) == (0.6, 0.8)


def test_a_pose_with_covariance_round_trips_with_36_values():
    name = schema_name("geometry_msgs/PoseWithCovarianceStamped")
    text = concatenated_definition("geometry_msgs/PoseWithCovarianceStamped")
    cov = [float(i) for i in range(36)]
    msg = {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "w"},
           "pose": {"pose": {"position": {"x": 1.0, "y": 2.0, "z": 3.0},
                             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}, "covariance": cov}}
    back = generate_dynamic(name, text)[name](serialize_dynamic(name, text)[name](msg))
    assert list(back.pose.covariance) == cov and back.pose.pose.position.z == 3.0
