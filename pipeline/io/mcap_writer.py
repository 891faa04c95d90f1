"""Write a logged drive as a ROS 2 MCAP file, as rosbag2 would record it, without a ROS install.

A drive file is an MCAP with profile ``ros2``: message encoding ``cdr``, schema encoding ``ros2msg`` with
the texts of ``ros2_schemas.py``, chunked and compressed (``zstd``, ``lz4`` or ``none``), with chunk
indexes and summary statistics so readers can seek by topic and time. The topics are the caller's; the
message type of each is fixed by the method that writes it:

==========================  ===================================  =====================================
method                      message type                         typical topic
==========================  ===================================  =====================================
``write_tf_static``         ``tf2_msgs/msg/TFMessage``           ``/tf_static`` (once, near the start)
``write_camera_info``       ``sensor_msgs/msg/CameraInfo``       ``/camera/camera_info``
``write_compressed_image``  ``sensor_msgs/msg/CompressedImage``  ``/camera/image_raw/compressed``
``write_image``             ``sensor_msgs/msg/Image``            ``/camera/image_raw``
``write_cloud``             ``sensor_msgs/msg/PointCloud2``      ``/lidar/points``
==========================  ===================================  =====================================

A topic keeps the type of its first message; writing another type to it raises ``ValueError`` (mcap_ros2
would otherwise encode with the new schema under the old channel and corrupt the file).

Three clocks, all integer nanoseconds:

- ``header.stamp`` (``stamp_ns``): the sensor acquisition time set by the driver (scan time, exposure
  time). This is the clock to pair LiDAR scans with camera frames on.
- MCAP ``log_time`` (``log_time_ns``): when the recorder received the message; later than the stamp by
  transport and driver latency. MCAP indexes and filters on it.
- MCAP ``publish_time``: written equal to ``log_time``, as rosbag2 does where the middleware gives no send
  time. It is passed explicitly, never left to a library default (mcap_ros2 would default ``log_time``
  to the wall clock, and mcap_protobuf defaults ``publish_time`` to it).

Each channel's messages get the MCAP ``sequence`` 0, 1, 2, ... in write order.

Frames: a cloud's ``header.frame_id`` is the LiDAR frame; an image and its CameraInfo share the camera's
optical frame (x right, y down, z forward). ``/tf_static`` holds ``T_parent_child`` for each
``(parent, child)`` pair (see ``ros2_transforms.py``), so the extrinsic ``T_cam_lidar`` follows from the
tree. CameraInfo is written with ``r`` = identity and ``p = [K | 0]`` (an unrectified monocular camera).
"""

from __future__ import annotations

import os
from typing import Any

import cv2
import numpy as np
from mcap.records import Schema
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer

from pipeline.io.pointcloud2 import finite_mask, make_cloud_message
from pipeline.io.ros2_schemas import SCHEMAS, header_msg
from pipeline.io.ros2_transforms import tf_message_from_rigid

__all__ = ["DriveWriter", "COMPRESSIONS"]

COMPRESSIONS: dict[str, CompressionType] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}

_IMAGE_ENCODINGS = {"bgr8": 3, "rgb8": 3, "mono8": 1}
_COMPRESSED_FORMATS = {"jpeg": ".jpg", "png": ".png"}


def _check_uint8_image(image: np.ndarray, channels: int, what: str) -> np.ndarray:
    image = np.asarray(image)
    expected = "(H, W)" if channels == 1 else f"(H, W, {channels})"
    ok_shape = image.ndim == 2 if channels == 1 else (image.ndim == 3 and image.shape[2] == channels)
    if not ok_shape or image.dtype != np.uint8 or image.size == 0:
        raise ValueError(
            f"{what} must be a non-empty {expected} uint8 array, got {image.dtype} {image.shape}"
        )
    return image


class DriveWriter:
    """Context manager writing one drive MCAP; see the module docstring for topics, clocks and frames.

    ``compression`` is ``"zstd"`` (default, smaller), ``"lz4"`` (about 2x faster to read) or ``"none"``;
    ``chunk_size`` is the uncompressed chunk size in bytes. The file is finished (summary written) and
    closed on leaving the ``with`` block or on :meth:`close`, also after an exception, so what was written
    stays readable."""

    def __init__(self, path: str | os.PathLike, *, compression: str = "zstd", chunk_size: int = 1 << 20):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        self.path = os.fspath(path)
        self._file = open(self.path, "wb")
        try:
            self._writer = Writer(
                self._file, chunk_size=int(chunk_size), compression=COMPRESSIONS[compression]
            )
        except BaseException:
            self._file.close()
            raise
        self._schemas: dict[str, Schema] = {}
        self._topic_types: dict[str, str] = {}
        self._sequences: dict[str, int] = {}
        self._closed = False

    def __enter__(self) -> DriveWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Write the summary section and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def _write(self, topic: str, type_name: str, message: dict[str, Any], log_time_ns: int) -> None:
        if self._closed:
            raise ValueError(f"{self.path} is closed")
        if isinstance(log_time_ns, (bool, np.bool_)) or not isinstance(log_time_ns, (int, np.integer)):
            raise TypeError(f"log_time_ns must be an integer, got {type(log_time_ns).__name__}")
        if log_time_ns < 0:
            raise ValueError(f"log_time_ns must be >= 0, got {log_time_ns}")
        known = self._topic_types.setdefault(topic, type_name)
        if known != type_name:
            raise ValueError(f"topic {topic!r} already holds {known}; cannot write {type_name} to it")
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._schemas[type_name] = self._writer.register_msgdef(type_name, SCHEMAS[type_name])
        sequence = self._sequences.get(topic, 0)
        log_time = int(log_time_ns)
        self._writer.write_message(
            topic, schema, message, log_time=log_time, publish_time=log_time, sequence=sequence
        )
        self._sequences[topic] = sequence + 1

    def write_tf_static(
        self,
        transforms: list[tuple[str, str, np.ndarray]],
        stamp_ns: int,
        log_time_ns: int,
        topic: str = "/tf_static",
    ) -> None:
        """One ``TFMessage`` holding each ``(parent_frame_id, child_frame_id, T_parent_child)``."""
        if not transforms:
            raise ValueError("write_tf_static needs at least one transform")
        message = tf_message_from_rigid(transforms, stamp_ns)
        self._write(topic, "tf2_msgs/msg/TFMessage", message, log_time_ns)

    def write_camera_info(
        self,
        topic: str,
        stamp_ns: int,
        log_time_ns: int,
        frame_id: str,
        width: int,
        height: int,
        K: np.ndarray,
        D: np.ndarray,
        distortion_model: str = "plumb_bob",
    ) -> None:
        """``CameraInfo`` with intrinsics ``K`` (3x3), distortion ``D`` (5 for plumb_bob), ``r`` = I,
        ``p = [K | 0]``."""
        K = np.asarray(K, dtype=np.float64)
        D = np.asarray(D, dtype=np.float64)
        if K.shape != (3, 3) or not np.isfinite(K).all():
            raise ValueError(f"K must be a finite 3x3 matrix, got shape {K.shape}")
        if D.ndim != 1 or not np.isfinite(D).all():
            raise ValueError(f"D must be a finite 1-D array, got shape {D.shape}")
        if distortion_model == "plumb_bob" and D.size != 5:
            raise ValueError(f"plumb_bob needs 5 distortion coefficients (k1 k2 t1 t2 k3), got {D.size}")
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"width and height must be positive, got {width} x {height}")
        P = np.hstack([K, np.zeros((3, 1))])
        message = {
            "header": header_msg(stamp_ns, frame_id),
            "height": int(height),
            "width": int(width),
            "distortion_model": distortion_model,
            "d": D.tolist(),
            "k": K.reshape(9).tolist(),
            "r": np.eye(3).reshape(9).tolist(),
            "p": P.reshape(12).tolist(),
        }
        self._write(topic, "sensor_msgs/msg/CameraInfo", message, log_time_ns)

    def write_compressed_image(
        self,
        topic: str,
        stamp_ns: int,
        log_time_ns: int,
        frame_id: str,
        image_bgr: np.ndarray,
        format: str = "jpeg",
        quality: int = 90,
    ) -> None:
        """``CompressedImage`` of a BGR ``(H, W, 3)`` (or grey ``(H, W)``) uint8 image, encoded by OpenCV as
        ``"jpeg"`` (``quality`` 0..100) or lossless ``"png"`` (``quality`` unused)."""
        extension = _COMPRESSED_FORMATS.get(format)
        if extension is None:
            raise ValueError(f"format must be one of {sorted(_COMPRESSED_FORMATS)}, got {format!r}")
        image = np.asarray(image_bgr)
        _check_uint8_image(image, 1 if image.ndim == 2 else 3, "image_bgr")
        params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if format == "jpeg" else []
        ok, encoded = cv2.imencode(extension, image, params)
        if not ok:
            raise ValueError(f"OpenCV could not encode a {image.shape} image as {format}")
        self.write_encoded_image(topic, stamp_ns, log_time_ns, frame_id, encoded.tobytes(), format)

    def write_encoded_image(self, topic: str, stamp_ns: int, log_time_ns: int, frame_id: str, data: bytes,
                            format: str) -> None:
        """``CompressedImage`` of already encoded bytes (``format`` ``"jpeg"`` or ``"png"``), written as they are."""
        message = {"header": header_msg(stamp_ns, frame_id), "format": format, "data": data}
        self._write(topic, "sensor_msgs/msg/CompressedImage", message, log_time_ns)

    def write_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record ``name`` holding ``data`` (string keys and values)."""
        self._writer.add_metadata(name, data)

    def write_image(
        self,
        topic: str,
        stamp_ns: int,
        log_time_ns: int,
        frame_id: str,
        image: np.ndarray,
        encoding: str = "bgr8",
    ) -> None:
        """Raw ``Image``: ``bgr8`` / ``rgb8`` for ``(H, W, 3)`` uint8 (channel order as given), ``mono8`` for
        ``(H, W)``; ``step = W * channels``, rows unpadded."""
        channels = _IMAGE_ENCODINGS.get(encoding)
        if channels is None:
            raise ValueError(f"encoding must be one of {sorted(_IMAGE_ENCODINGS)}, got {encoding!r}")
        image = _check_uint8_image(image, channels, f"a {encoding} image")
        height, width = image.shape[:2]
        message = {
            "header": header_msg(stamp_ns, frame_id),
            "height": int(height),
            "width": int(width),
            "encoding": encoding,
            "is_bigendian": 0,
            "step": int(width * channels),
            "data": np.ascontiguousarray(image).tobytes(),
        }
        self._write(topic, "sensor_msgs/msg/Image", message, log_time_ns)

    def write_cloud(
        self,
        topic: str,
        stamp_ns: int,
        log_time_ns: int,
        frame_id: str,
        points: np.ndarray,
        height: int = 1,
    ) -> None:
        """``PointCloud2`` of a structured point array in any layout (e.g. ``pointcloud2.LAYOUTS``); the
        fields list and ``point_step`` follow the dtype. ``height > 1`` writes an organised cloud
        (``width = N // height``). ``is_dense`` is set from whether every x, y, z is finite."""
        points = np.asarray(points)
        names = points.dtype.names or ()
        is_dense = bool(finite_mask(points).all()) if {"x", "y", "z"} <= set(names) else True
        message = make_cloud_message(points, stamp_ns, frame_id, height=height, is_dense=is_dense)
        self._write(topic, "sensor_msgs/msg/PointCloud2", message, log_time_ns)
