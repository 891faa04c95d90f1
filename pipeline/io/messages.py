"""Decoded drive messages of the three MCAP profiles -> calibpipe's normalised values.

:mod:`pipeline.io.mcap_reader` decodes each MCAP message with the decoder of its encoding and hands the decoded
object here, together with its *family* (from the channel's message encoding) and its *type* (from the schema
name). Nothing here touches a file.

==========  ================  =======================  ==========================================
family      message encoding  schema encoding / names  decoded by
==========  ================  =======================  ==========================================
``ros2``    ``cdr``           ``ros2msg``,             ``mcap_ros2`` (attributes; ``header.stamp``
                              ``sensor_msgs/msg/X``    has ``sec``/``nanosec``; CameraInfo ``d``/``k``)
``ros1``    ``ros1``          ``ros1msg``,             ``mcap_ros1`` / genpy (``header.stamp`` is a
                              ``sensor_msgs/X``        genpy ``Time`` with ``secs``/``nsecs``; ``D``/``K``)
``foxglove`` ``protobuf``     ``protobuf``,            ``mcap_protobuf`` (``timestamp`` is a
                              ``foxglove.X``           ``google.protobuf.Timestamp``; ``D``/``K``)
==========  ================  =======================  ==========================================

Types are named by :func:`message_type`: ROS 2 ``pkg/msg/Type`` and ROS 1 ``pkg/Type`` both become
``pkg/Type``; foxglove names stay as they are. Each type has a kind (:func:`kind_of`): ``cloud``
(``sensor_msgs/PointCloud2``, ``foxglove.PointCloud``), ``image`` (``sensor_msgs/Image``,
``sensor_msgs/CompressedImage``, ``foxglove.CompressedImage``, ``foxglove.RawImage``), ``camera_info``
(``sensor_msgs/CameraInfo``, ``foxglove.CameraCalibration``), ``transforms`` (``tf2_msgs/TFMessage``,
``foxglove.FrameTransform``, ``foxglove.FrameTransforms``); any other type is ``other``.

Values returned:

- stamps: integer nanoseconds of the header stamp (foxglove ``timestamp``), with the frame id;
- clouds: ``(N, 3)`` float32 x, y, z in metres in the cloud's frame, NaN/inf kept (the reader drops them). The
  field layout comes from the message (PointCloud2 ``fields``; foxglove ``PackedElementField`` types, which are
  numbered UINT8=1 INT8=2 UINT16=3 INT16=4 UINT32=5 INT32=6 FLOAT32=7 FLOAT64=8, mapped explicitly to the ROS
  numbers of :mod:`pipeline.io.pointcloud2`; foxglove data is little-endian). A foxglove cloud's ``pose`` (the
  cloud origin in ``frame_id``) is applied when set and not the identity; an unset or all-zero orientation is
  the identity;
- images: ``(H, W, 3)`` uint8 BGR. Raw ``bgr8``, ``rgb8`` and ``mono8`` (grey repeated into three channels),
  rows read at ``step`` bytes so row padding is skipped; compressed data (jpeg, png, anything OpenCV reads)
  through ``cv2.imdecode`` in colour. Any failure is an :class:`ImageDecodeError` with the reason;
- camera intrinsics: ``K`` (3, 3) float64 and the 5 plumb_bob coefficients ``[k1, k2, p1, p2, k3]``
  (:func:`pipeline.core.camera.plumb_bob_coefficients`);
- transforms: ``(parent, child, T_parent_child, stamp_ns)``, ``T_parent_child`` mapping points in the child frame
  into the parent frame (see :mod:`pipeline.io.ros2_transforms`), quaternions ``[x, y, z, w]``.

Malformed content raises ``ValueError`` with a one-line reason; the reader adds the file, topic and index.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from pipeline.core.geometry import make_transform, quaternion_xyzw_to_matrix, transform_points
from pipeline.io.pointcloud2 import (
    FLOAT32,
    FLOAT64,
    INT8,
    INT16,
    INT32,
    UINT8,
    UINT16,
    UINT32,
    cloud_to_array,
    finite_xyz_float32,
)
from pipeline.io.ros2_schemas import ns_from_time_msg
from pipeline.io.ros2_transforms import rigid_from_tf_message, transform_msg_to_rigid

__all__ = [
    "ROS2",
    "ROS1",
    "FOXGLOVE",
    "FAMILIES",
    "KINDS",
    "ImageDecodeError",
    "message_type",
    "kind_of",
    "stamp_and_frame",
    "cloud_xyz",
    "image_bgr",
    "intrinsics",
    "transforms",
]

ROS2, ROS1, FOXGLOVE = "ros2", "ros1", "foxglove"
FAMILIES: dict[str, str] = {"cdr": ROS2, "ros1": ROS1, "protobuf": FOXGLOVE}
"""Message encoding -> family."""

KINDS = ("cloud", "image", "camera_info", "transforms")

_KIND_OF_TYPE: dict[str, str] = {
    "sensor_msgs/PointCloud2": "cloud",
    "foxglove.PointCloud": "cloud",
    "sensor_msgs/Image": "image",
    "sensor_msgs/CompressedImage": "image",
    "foxglove.CompressedImage": "image",
    "foxglove.RawImage": "image",
    "sensor_msgs/CameraInfo": "camera_info",
    "foxglove.CameraCalibration": "camera_info",
    "tf2_msgs/TFMessage": "transforms",
    "foxglove.FrameTransform": "transforms",
    "foxglove.FrameTransforms": "transforms",
}
_COMPRESSED_TYPES = ("sensor_msgs/CompressedImage", "foxglove.CompressedImage")

# foxglove PackedElementField.NumericType -> ROS PointField datatype.
_FOXGLOVE_NUMERIC_TYPES: dict[int, int] = {
    1: UINT8,
    2: INT8,
    3: UINT16,
    4: INT16,
    5: UINT32,
    6: INT32,
    7: FLOAT32,
    8: FLOAT64,
}

_RAW_CHANNELS: dict[str, int] = {"bgr8": 3, "rgb8": 3, "mono8": 1}


class ImageDecodeError(ValueError):
    """An image message whose pixels cannot be turned into a BGR image (the reason is the message)."""


def message_type(schema_name: str) -> str:
    """``pkg/Type`` of a ROS 2 ``pkg/msg/Type`` or ROS 1 ``pkg/Type`` schema name; other names unchanged."""
    package, sep, rest = schema_name.partition("/msg/")
    return f"{package}/{rest}" if sep and "/" not in package else schema_name


def kind_of(schema_name: str) -> str:
    """``cloud``, ``image``, ``camera_info``, ``transforms`` or ``other`` for a schema name."""
    return _KIND_OF_TYPE.get(message_type(schema_name), "other")


def _time_ns(stamp: Any, family: str) -> int:
    if family == FOXGLOVE:
        return int(stamp.ToNanoseconds())
    if family == ROS1:
        return int(stamp.to_nsec())
    return ns_from_time_msg(stamp)


def stamp_and_frame(msg: Any, family: str) -> tuple[int, str]:
    """``(stamp_ns, frame_id)`` of a cloud, image or camera-info message of any family."""
    if family == FOXGLOVE:
        return _time_ns(msg.timestamp, family), str(msg.frame_id)
    return _time_ns(msg.header.stamp, family), str(msg.header.frame_id)


def _foxglove_fields(msg: Any) -> list[dict[str, Any]]:
    fields = []
    for field in msg.fields:
        datatype = _FOXGLOVE_NUMERIC_TYPES.get(int(field.type))
        if datatype is None:
            raise ValueError(
                f"PackedElementField {field.name!r} has numeric type {field.type} (expected 1..8: UINT8..FLOAT64)"
            )
        fields.append({"name": field.name, "offset": int(field.offset), "datatype": datatype, "count": 1})
    return fields


def _foxglove_points(msg: Any) -> np.ndarray:
    """A foxglove.PointCloud as a flat structured array, through the PointCloud2 reader."""
    stride, data = int(msg.point_stride), msg.data
    if not data:
        return np.empty(0, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    if stride <= 0 or len(data) % stride:
        raise ValueError(f"PointCloud data has {len(data)} bytes, not a multiple of point_stride {stride}")
    n_points = len(data) // stride
    as_pointcloud2 = {
        "height": 1,
        "width": n_points,
        "point_step": stride,
        "row_step": n_points * stride,
        "fields": _foxglove_fields(msg),
        "is_bigendian": False,
        "data": data,
    }
    return cloud_to_array(as_pointcloud2)


def _foxglove_pose(msg: Any) -> np.ndarray | None:
    """``T_frame_cloud`` of a foxglove.PointCloud's pose, or None when unset or the identity."""
    if not msg.HasField("pose"):
        return None
    position, orientation = msg.pose.position, msg.pose.orientation
    quaternion_xyzw = [orientation.x, orientation.y, orientation.z, orientation.w]
    rotation = np.eye(3) if not any(quaternion_xyzw) else quaternion_xyzw_to_matrix(quaternion_xyzw)
    T = make_transform(rotation, [position.x, position.y, position.z])
    return None if np.array_equal(T, np.eye(4)) else T


def cloud_xyz(msg: Any, type_name: str) -> tuple[np.ndarray, int]:
    """``((M, 3) float32, dropped)``: the finite points' coordinates in the cloud's frame of a PointCloud2 (ROS 1 or 2)
    or foxglove.PointCloud, and the number of points with a NaN or infinite coordinate left out."""
    if type_name != "foxglove.PointCloud":
        return finite_xyz_float32(cloud_to_array(msg))
    xyz, dropped = finite_xyz_float32(_foxglove_points(msg))
    T = _foxglove_pose(msg)
    return (xyz if T is None else transform_points(T, xyz.astype(np.float64)).astype(np.float32)), dropped


def _raw_bgr(height: int, width: int, encoding: str, step: int, data: bytes) -> np.ndarray:
    channels = _RAW_CHANNELS.get(encoding)
    if channels is None:
        raise ImageDecodeError(f"unsupported encoding {encoding!r} (expected one of {sorted(_RAW_CHANNELS)})")
    row_bytes = width * channels
    if height <= 0 or width <= 0:
        raise ImageDecodeError(f"empty {width}x{height} image")
    needed = (height - 1) * step + row_bytes
    if step < row_bytes or len(data) < needed:
        raise ImageDecodeError(
            f"{encoding} {width}x{height} with step {step} needs {needed} bytes (step >= {row_bytes}), "
            f"got {len(data)}"
        )
    pixels = np.ndarray((height, width, channels), np.uint8, buffer=data, strides=(step, channels, 1))
    if encoding == "mono8":
        return np.repeat(pixels, 3, axis=2)
    return np.ascontiguousarray(pixels[..., ::-1] if encoding == "rgb8" else pixels)


def _compressed_bgr(data: bytes, format: str) -> np.ndarray:
    if not data:
        raise ImageDecodeError(f"no image data (format {format!r})")
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error as exc:
        raise ImageDecodeError(f"OpenCV cannot decode {len(data)} bytes of format {format!r}: {exc}") from exc
    if image is None:
        raise ImageDecodeError(f"{len(data)} bytes of format {format!r} do not decode as an image")
    return image


def image_bgr(msg: Any, type_name: str) -> np.ndarray:
    """``(H, W, 3)`` uint8 BGR pixels of an Image / CompressedImage (ROS 1 or 2) or foxglove Compressed/RawImage.

    Raises :class:`ImageDecodeError` when the pixels cannot be read."""
    if type_name in _COMPRESSED_TYPES:
        return _compressed_bgr(msg.data, str(msg.format))
    return _raw_bgr(int(msg.height), int(msg.width), str(msg.encoding), int(msg.step), msg.data)


def intrinsics(msg: Any, family: str) -> tuple[str, int, int, str, np.ndarray, np.ndarray]:
    """``(frame_id, width, height, distortion_model, K (3, 3), D as written)`` of a CameraInfo / CameraCalibration.

    ROS 2 names the arrays ``k``/``d``; ROS 1 and foxglove ``K``/``D``."""
    K, D = (msg.k, msg.d) if family == ROS2 else (msg.K, msg.D)
    K = np.asarray(K, dtype=np.float64)
    if K.size != 9:
        raise ValueError(f"K has {K.size} values, expected 9")
    D = np.asarray(D, dtype=np.float64).reshape(-1)
    frame_id = stamp_and_frame(msg, family)[1]
    return frame_id, int(msg.width), int(msg.height), str(msg.distortion_model), K.reshape(3, 3), D


def _foxglove_transform(msg: Any) -> tuple[str, str, np.ndarray, int]:
    parent, child = str(msg.parent_frame_id), str(msg.child_frame_id)
    T = transform_msg_to_rigid(msg, f"{parent} -> {child}")  # translation {x, y, z} and rotation {x, y, z, w}
    return parent, child, T, _time_ns(msg.timestamp, FOXGLOVE)


def transforms(msg: Any, type_name: str, family: str) -> list[tuple[str, str, np.ndarray, int]]:
    """``(parent, child, T_parent_child, stamp_ns)`` of each transform in a TFMessage (ROS 1 or 2) or a foxglove
    FrameTransform / FrameTransforms, in message order."""
    if type_name == "foxglove.FrameTransform":
        return [_foxglove_transform(msg)]
    if type_name == "foxglove.FrameTransforms":
        return [_foxglove_transform(transform) for transform in msg.transforms]
    if family == ROS2:
        return rigid_from_tf_message(msg)
    out = []
    for stamped in msg.transforms:
        parent, child = str(stamped.header.frame_id), str(stamped.child_frame_id)
        out.append((parent, child, transform_msg_to_rigid(stamped.transform, f"{parent} -> {child}"),
                    _time_ns(stamped.header.stamp, family)))
    return out
