"""The ROS 2 message definitions an MCAP of poses needs, as ``ros2msg`` schema text.

A schema is the concatenated form ROS 2 tools write and read (``ros2 bag``, Foxglove, mcap-ros2):
the message's own definition, then each type it uses, once, after a line of 80 ``=`` and a line
``MSG: package/Type``.  The fields are those of the ROS 2 packages (``builtin_interfaces``,
``std_msgs``, ``geometry_msgs``, ``tf2_msgs``); types inside one package are named without it, as
their ``.msg`` files do.
"""

from __future__ import annotations

DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/PoseWithCovarianceStamped": "std_msgs/Header header\nPoseWithCovariance pose\n",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
}
"""``package/Type`` -> the definition's fields."""

_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
                         "uint32", "int64", "uint64", "string", "wstring"})
SEPARATOR = "=" * 80


def _dependencies(name: str) -> list[str]:
    """The types ``name``'s fields use, as ``package/Type``, in field order."""
    pkg = name.split("/")[0]
    out = []
    for line in DEFINITIONS[name].splitlines():
        t = line.split()[0].split("[")[0]
        if t in _PRIMITIVES:
            continue
        out.append(t if "/" in t else f"{pkg}/{t}")
    return out


def schema_name(name: str) -> str:
    """The ROS 2 type name a schema carries: ``tf2_msgs/TFMessage`` -> ``tf2_msgs/msg/TFMessage``."""
    pkg, typ = name.split("/")
    return f"{pkg}/msg/{typ}"


def concatenated_definition(name: str) -> str:
    """``name``'s definition followed by every type it uses, depth first, each once."""
    order: list[str] = []

    def visit(n: str) -> None:
        for d in _dependencies(n):
            if d not in order:
                order.append(d)
                visit(d)

    visit(name)
    parts = [DEFINITIONS[name]]
    for d in order:
        parts.append(f"{SEPARATOR}\nMSG: {d}\n{DEFINITIONS[d]}")
    return "\n".join(parts)
