"""Exports of tracked poses: ROS 2 MCAP (:mod:`survive_py.export.mcap_poses`, message definitions in
:mod:`survive_py.export.ros2_msgs`), used by ``survive-py export`` (docs/export.md)."""
