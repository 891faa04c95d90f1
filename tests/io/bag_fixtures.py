"""Fixture bags for the tests that read ROS bags (tests/io/test_rosbag_source.py, tests/data/importers/test_rosbag.py),
written with rosbags' own writers: ROS 1 (uncompressed, lz4 and bz2 chunks) and ROS 2 (sqlite3 and mcap storage).

:class:`Bag` builds messages with rosbags' message classes (the noetic store for ROS 1, humble for ROS 2) and writes
them in record-time order (each message logged :data:`LATENCY` after its header stamp, transforms at their stamp);
:func:`small_bag` is one scan, one image and one CameraInfo with a chosen kind of tf. Without rosbags (the ``import``
extra) :class:`Bag` skips the test.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform, matrix_to_quaternion_xyzw
from pipeline.io.pointcloud2 import VELODYNE_XYZIRT
from pipeline.io.rosbag_source import EXTRA_HINT

try:  # the import extra; without it the tests that write bags skip
    from rosbags.rosbag1 import Reader as Ros1Reader
    from rosbags.rosbag1 import Writer as Ros1Writer
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Ros2Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
except ImportError:
    Ros1Reader = Ros1Writer = StoragePlugin = Ros2Writer = Stores = get_types_from_msg = get_typestore = None


def require_rosbags() -> None:
    if get_typestore is None:
        pytest.skip(f"needs rosbags ({EXTRA_HINT})")


T0 = 1_700_000_000_123_456_789
LATENCY = 3_000_000  # record time - header stamp, ns
K = np.array([[500.0, 0.0, 320.5], [0.0, 501.0, 240.25], [0.0, 0.0, 1.0]])
D = np.array([-0.25, 0.08, 0.001, -0.0005, 0.0])
H, W = 24, 32
T_BASE_LIDAR = make_transform(euler_xyz_to_matrix(0.01, -0.02, 0.3), [1.2, 0.1, 1.8])
T_BASE_CAMERA = make_transform(euler_xyz_to_matrix(-1.6, 0.03, -1.5), [1.4, -0.2, 1.5])
T_CAMERA_LIDAR = invert_transform(T_BASE_CAMERA) @ T_BASE_LIDAR

EXTRA_MSGS = {  # not in the stores rosbags ships (the noetic one has no tf2_msgs)
    "velodyne_msgs/msg/VelodynePacket": "time stamp\nuint8[1206] data\n",
    "velodyne_msgs/msg/VelodyneScan": "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets\n",
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "tf/msg/tfMessage": "geometry_msgs/TransformStamped[] transforms\n",  # ROS 1 before tf2
}


# ---------------------------------------------------------------------------------------------------------- writing
class Bag:
    """Builds messages of one bag format with rosbags' own message classes and writes them."""

    def __init__(self, format: str):
        require_rosbags()
        self.format = format
        self.ros1 = format.startswith("ros1")
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        for name, text in EXTRA_MSGS.items():
            if name not in self.store.types:
                self.store.register(get_types_from_msg(text, name))
        self.messages: list[tuple[str, str, int, object]] = []

    def type(self, name: str):
        return self.store.types[name]

    def header(self, stamp_ns: int, frame_id: str):
        stamp = self.type("builtin_interfaces/msg/Time")(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        Header = self.type("std_msgs/msg/Header")
        return Header(seq=0, stamp=stamp, frame_id=frame_id) if self.ros1 else Header(stamp=stamp, frame_id=frame_id)

    def add(self, topic: str, msgtype: str, log_time_ns: int, msg: object) -> None:
        self.messages.append((topic, msgtype, log_time_ns, msg))

    def cloud(self, topic: str, stamp_ns: int, frame_id: str, points: np.ndarray, height: int = 1) -> None:
        PointField = self.type("sensor_msgs/msg/PointField")
        datatypes = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}
        fields = [PointField(name=name, offset=points.dtype.fields[name][1],
                             datatype=datatypes[points.dtype[name].str[1:]], count=1) for name in points.dtype.names]
        big = any(points.dtype[name].byteorder == ">" for name in points.dtype.names)
        width = points.size // height
        msg = self.type("sensor_msgs/msg/PointCloud2")(
            header=self.header(stamp_ns, frame_id), height=height, width=width, fields=fields, is_bigendian=big,
            point_step=points.dtype.itemsize, row_step=width * points.dtype.itemsize,
            data=np.frombuffer(points.tobytes(), np.uint8), is_dense=False)
        self.add(topic, "sensor_msgs/msg/PointCloud2", stamp_ns + LATENCY, msg)

    def compressed(self, topic: str, stamp_ns: int, frame_id: str, data: bytes, format: str) -> None:
        msg = self.type("sensor_msgs/msg/CompressedImage")(header=self.header(stamp_ns, frame_id), format=format,
                                                         data=np.frombuffer(data, np.uint8))
        self.add(topic, "sensor_msgs/msg/CompressedImage", stamp_ns + LATENCY, msg)

    def raw(self, topic: str, stamp_ns: int, frame_id: str, pixels: np.ndarray, encoding: str, pad: int = 0) -> None:
        height, width = pixels.shape[:2]
        row = pixels.reshape(height, -1)
        rows = np.concatenate([row, np.full((height, pad), 255, np.uint8)], axis=1) if pad else row
        msg = self.type("sensor_msgs/msg/Image")(
            header=self.header(stamp_ns, frame_id), height=height, width=width, encoding=encoding, is_bigendian=0,
            step=rows.shape[1], data=np.ascontiguousarray(rows).reshape(-1))
        self.add(topic, "sensor_msgs/msg/Image", stamp_ns + LATENCY, msg)

    def camera_info(self, topic: str, stamp_ns: int, frame_id: str, K: np.ndarray, D: np.ndarray, width: int = W,
                    height: int = H, model: str = "plumb_bob") -> None:
        arrays = {"D": np.asarray(D, np.float64), "K": K.reshape(-1), "R": np.eye(3).reshape(-1),
                  "P": np.hstack([K, np.zeros((3, 1))]).reshape(-1)}
        if not self.ros1:
            arrays = {name.lower(): value for name, value in arrays.items()}
        roi = self.type("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0,
                                                           do_rectify=False)
        msg = self.type("sensor_msgs/msg/CameraInfo")(
            header=self.header(stamp_ns, frame_id), height=height, width=width, distortion_model=model, **arrays,
            binning_x=0, binning_y=0, roi=roi)
        self.add(topic, "sensor_msgs/msg/CameraInfo", stamp_ns + LATENCY, msg)

    def tf(self, topic: str, stamp_ns: int, edges: list[tuple[str, str, np.ndarray]],
           msgtype: str = "tf2_msgs/msg/TFMessage") -> None:
        transforms = []
        for parent, child, T in edges:
            qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion_xyzw(T[:3, :3]))
            tx, ty, tz = (float(v) for v in T[:3, 3])
            transform = self.type("geometry_msgs/msg/Transform")(
                translation=self.type("geometry_msgs/msg/Vector3")(x=tx, y=ty, z=tz),
                rotation=self.type("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw))
            transforms.append(self.type("geometry_msgs/msg/TransformStamped")(
                header=self.header(stamp_ns, parent), child_frame_id=child, transform=transform))
        self.add(topic, msgtype, stamp_ns, self.type(msgtype)(transforms=transforms))

    def velodyne_scan(self, topic: str, stamp_ns: int) -> None:
        Packet = self.type("velodyne_msgs/msg/VelodynePacket")
        stamp = self.header(stamp_ns, "velodyne").stamp
        msg = self.type("velodyne_msgs/msg/VelodyneScan")(
            header=self.header(stamp_ns, "velodyne"), packets=[Packet(stamp=stamp, data=np.zeros(1206, np.uint8))])
        self.add(topic, "velodyne_msgs/msg/VelodyneScan", stamp_ns + LATENCY, msg)

    def write(self, path: Path) -> Path:
        """The bag at ``path`` (``.bag`` added for ROS 1), messages in record-time order."""
        messages = sorted(self.messages, key=lambda m: m[2])
        if self.ros1:
            path = path.with_suffix(".bag")
            writer = Ros1Writer(path)
            if self.format != "ros1":
                writer.set_compression(Ros1Writer.CompressionFormat[self.format.split("-")[1].upper()])
            writer.chunk_threshold = 4096  # several chunks per bag
            serialize = self.store.serialize_ros1
        else:
            plugin = StoragePlugin.MCAP if self.format == "mcap" else StoragePlugin.SQLITE3
            writer = Ros2Writer(path, version=9, storage_plugin=plugin)
            serialize = self.store.serialize_cdr
        with writer:
            connections = {}
            for topic, msgtype, log_time, msg in messages:
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=self.store)
                writer.write(connections[topic], log_time, serialize(msg, msgtype))
        return path


def ring_points(rng: np.random.Generator, n: int) -> np.ndarray:
    points = np.zeros(n, VELODYNE_XYZIRT)
    for axis in "xyz":
        points[axis] = rng.normal(0, 20, n)
    points["intensity"] = rng.uniform(0, 255, n)
    points["ring"] = rng.integers(0, 32, n)
    points["time"] = rng.uniform(0, 0.1, n)
    return points


def smooth_image(rng: np.random.Generator) -> np.ndarray:
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 255 // W, yy * 255 // H, (xx + yy) * 127 // (H + W)], axis=-1)
    return (img + rng.integers(0, 3, img.shape)).clip(0, 255).astype(np.uint8)


def jpeg(image: np.ndarray) -> bytes:
    return cv2.imencode(".jpg", image)[1].tobytes()


def small_bag(tmp_path: Path, format: str = "db3", tf: str | None = None, clouds: tuple[str, ...] = ("/points",),
              packets: tuple[str, ...] = (), image: bool = True, info: bool = True) -> Path:
    """One scan, one image and one camera info per topic; ``tf`` "static", "dynamic" (static edges repeated on /tf and
    a moving odom -> base_link) or "moving" (the lidar edge moves)."""
    rng = np.random.default_rng(0)
    bag = Bag(format)
    for topic in clouds:
        bag.cloud(topic, T0, "lidar", ring_points(rng, 10))
    for topic in packets:
        bag.velodyne_scan(topic, T0)
    if image:
        bag.compressed("/image/compressed", T0, "camera_optical", jpeg(smooth_image(rng)), "jpeg")
    if info:
        bag.camera_info("/camera_info", T0, "camera_optical", K, D)
    for i in range(3):
        odom = make_transform(np.eye(3), [i * 0.5, 0.0, 0.0])
        lidar = T_BASE_LIDAR if tf != "moving" else make_transform(T_BASE_LIDAR[:3, :3], [i * 1e-3, 0, 0])
        if tf in ("dynamic", "moving"):
            bag.tf("/tf", T0 + i * 10_000_000, [("odom", "base_link", odom), ("base_link", "lidar", lidar),
                                               ("base_link", "camera_optical", T_BASE_CAMERA)])
    if tf == "static":
        bag.tf("/tf_static", T0, [("base_link", "lidar", T_BASE_LIDAR), ("base_link", "camera_optical", T_BASE_CAMERA)])
    return bag.write(tmp_path / f"small-{format}")
