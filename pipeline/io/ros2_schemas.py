"""ROS 2 message definitions (``ros2msg`` schema texts) for the messages a logged drive holds.

The texts are the public ROS 2 interface definitions (``ros2/common_interfaces`` for ``std_msgs``,
``sensor_msgs`` and ``geometry_msgs``; ``ros2/geometry2`` for ``tf2_msgs``; ``ros2/rcl_interfaces`` for
``builtin_interfaces``), stripped of comments, written out in rosbag2's concatenated format
(rosbag2 ``docs/message_definition_encoding.md``): the top-level ``.msg`` text first, with no header line,
then every dependency type, recursively, each after a line of exactly 80 ``=`` and a line
``MSG: pkg/msg/Type``. That is what rosbag2 stores in an MCAP Schema record (encoding ``ros2msg``) and what
``mcap_ros2.writer.Writer.register_msgdef`` takes.

Why embed ``builtin_interfaces/msg/Time`` although mcap_ros2 has one built in: the built-in one declares
``uint32 sec``, ROS 2 declares ``int32 sec``. The embedded text wins, so negative seconds decode right, and
the files match what rosbag2 writes.

Also here, because every message module needs them: the ``builtin_interfaces/Time`` <-> integer
nanoseconds conversion (:func:`time_msg_from_ns`, :func:`ns_from_time_msg`; ``sec`` is the floor of
``ns / 1e9`` and ``nanosec`` is always in ``[0, 1e9)``, as in ``rclcpp::Time``), :func:`header_msg`, and
:func:`msg_field`, which reads a field of either form a message comes in here (a decoded mcap_ros2 object,
fields as attributes, or a dict about to be written).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "SCHEMAS",
    "POINTCLOUD2",
    "COMPRESSED_IMAGE",
    "IMAGE",
    "CAMERA_INFO",
    "TF_MESSAGE",
    "time_msg_from_ns",
    "ns_from_time_msg",
    "header_msg",
    "msg_field",
]

_SEPARATOR = "=" * 80

# The .msg bodies, one per type, keyed by full type name.
_MSG: dict[str, str] = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "sensor_msgs/msg/PointField": (
        "uint8 INT8    = 1\n"
        "uint8 UINT8   = 2\n"
        "uint8 INT16   = 3\n"
        "uint8 UINT16  = 4\n"
        "uint8 INT32   = 5\n"
        "uint8 UINT32  = 6\n"
        "uint8 FLOAT32 = 7\n"
        "uint8 FLOAT64 = 8\n"
        "string name\n"
        "uint32 offset\n"
        "uint8  datatype\n"
        "uint32 count"
    ),
    "sensor_msgs/msg/PointCloud2": (
        "std_msgs/Header header\n"
        "uint32 height\n"
        "uint32 width\n"
        "PointField[] fields\n"
        "bool    is_bigendian\n"
        "uint32  point_step\n"
        "uint32  row_step\n"
        "uint8[] data\n"
        "bool is_dense"
    ),
    "sensor_msgs/msg/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data",
    "sensor_msgs/msg/Image": (
        "std_msgs/Header header\n"
        "uint32 height\n"
        "uint32 width\n"
        "string encoding\n"
        "uint8 is_bigendian\n"
        "uint32 step\n"
        "uint8[] data"
    ),
    "sensor_msgs/msg/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify"
    ),
    "sensor_msgs/msg/CameraInfo": (
        "std_msgs/Header header\n"
        "uint32 height\n"
        "uint32 width\n"
        "string distortion_model\n"
        "float64[] d\n"
        "float64[9] k\n"
        "float64[9] r\n"
        "float64[12] p\n"
        "uint32 binning_x\n"
        "uint32 binning_y\n"
        "RegionOfInterest roi"
    ),
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/msg/Transform": "Vector3 translation\nQuaternion rotation",
    "geometry_msgs/msg/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform"
    ),
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms",
}


def _concatenated(top: str, dependencies: list[str]) -> str:
    """rosbag2's concatenated text: the top-level body, then each dependency after a separator block."""
    parts = [_MSG[top]]
    for dep in dependencies:
        parts.append(f"{_SEPARATOR}\nMSG: {dep}\n{_MSG[dep]}")
    return "\n".join(parts)


_HEADER_DEPS = ["std_msgs/msg/Header", "builtin_interfaces/msg/Time"]

POINTCLOUD2 = _concatenated("sensor_msgs/msg/PointCloud2", [*_HEADER_DEPS, "sensor_msgs/msg/PointField"])
COMPRESSED_IMAGE = _concatenated("sensor_msgs/msg/CompressedImage", _HEADER_DEPS)
IMAGE = _concatenated("sensor_msgs/msg/Image", _HEADER_DEPS)
CAMERA_INFO = _concatenated("sensor_msgs/msg/CameraInfo", [*_HEADER_DEPS, "sensor_msgs/msg/RegionOfInterest"])
TF_MESSAGE = _concatenated(
    "tf2_msgs/msg/TFMessage",
    [
        "geometry_msgs/msg/TransformStamped",
        *_HEADER_DEPS,
        "geometry_msgs/msg/Transform",
        "geometry_msgs/msg/Vector3",
        "geometry_msgs/msg/Quaternion",
    ],
)

SCHEMAS: dict[str, str] = {
    "sensor_msgs/msg/PointCloud2": POINTCLOUD2,
    "sensor_msgs/msg/CompressedImage": COMPRESSED_IMAGE,
    "sensor_msgs/msg/Image": IMAGE,
    "sensor_msgs/msg/CameraInfo": CAMERA_INFO,
    "tf2_msgs/msg/TFMessage": TF_MESSAGE,
}

_NS_PER_S = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


def time_msg_from_ns(ns: int) -> dict[str, int]:
    """``builtin_interfaces/Time`` dict ``{"sec", "nanosec"}`` of an integer nanosecond time.

    Floats are refused (a float64 cannot hold a 2020s epoch time to the nanosecond); numpy integers are
    fine. ``sec`` must fit ``int32`` (times up to 2038-01-19)."""
    if isinstance(ns, (bool, np.bool_)) or not isinstance(ns, (int, np.integer)):
        raise TypeError(f"time must be an integer number of nanoseconds, got {type(ns).__name__} {ns!r}")
    sec, nanosec = divmod(int(ns), _NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise ValueError(f"time {ns} ns does not fit builtin_interfaces/Time (int32 seconds)")
    return {"sec": sec, "nanosec": nanosec}


def msg_field(msg: Any, name: str) -> Any:
    """Field ``name`` of a decoded message (an attribute) or of a message dict (a key)."""
    return msg[name] if isinstance(msg, dict) else getattr(msg, name)


def ns_from_time_msg(stamp: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (a decoded message or a dict)."""
    return int(msg_field(stamp, "sec")) * _NS_PER_S + int(msg_field(stamp, "nanosec"))


def header_msg(stamp_ns: int, frame_id: str) -> dict[str, Any]:
    """``std_msgs/Header`` dict with the acquisition time ``stamp_ns`` and ``frame_id``."""
    if not isinstance(frame_id, str):
        raise TypeError(f"frame_id must be a str, got {type(frame_id).__name__}")
    return {"stamp": time_msg_from_ns(stamp_ns), "frame_id": frame_id}
