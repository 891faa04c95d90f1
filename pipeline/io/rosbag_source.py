"""Read a ROS 1 bag or a ROS 2 bag folder (through ``rosbags``) as calibpipe's records, streaming.

What is read:

- ROS 1: one ``.bag`` file (format 2.0; chunks uncompressed, lz4 or bz2), indexed (a ``.bag.active`` file left by a
  killed recording needs ``rosbag reindex`` first);
- ROS 2: a bag folder (``metadata.yaml`` with ``.db3`` (sqlite3) or ``.mcap`` storage files, zstd file or message
  compression); a ``.db3`` / ``.mcap`` file inside such a folder opens the folder; a bare ``.db3`` / ``.mcap`` storage
  file without a folder is read on its own.

Message definitions come from the bag (ROS 1 connection records, ROS 2 mcap schemas or db3 definitions); a ROS 2 bag
that stores none (rosbag2 before Iron) is read with the Humble definitions, which the sensor and tf types share.
``rosbags`` is an optional dependency (the ``import`` extra): without it :func:`open_bag` raises :class:`BagError`
naming ``pip install 'calibpipe[import]'``; nothing here imports it before then.

API (``open_bag`` resolves the topics and raises on any problem with them before anything is decoded)::

    with open_bag(path, lidar_topic=None, image_topic=None, camera_info_topic=None) as bag:
        bag.topics                 # every topic: BagTopic(topic, msgtype, count, kind), sorted by name
        bag.camera_info()          # BagCameraInfo of the first CameraInfo message
        bag.extrinsic()            # StaticExtrinsic (T_camera_lidar) or None (then the importer needs --initial)
        for record in bag.records():   # Scan and EncodedImage merged, in record-time order
            ...
        bag.scans(), bag.images()  # one topic each, in record-time order
        bag.warnings               # one-line notes (why extrinsic() is None, a re-published tf child, ...)

Topic choice follows calibrate's: the one PointCloud2 topic, the one Image or CompressedImage topic and the one
CameraInfo topic that have messages, or the topics named by ``--lidar-topic``, ``--image-topic`` and
``--camera-info-topic``; several of a kind without the option, or none, is a one-line :class:`BagError` (listing them,
naming the option). LiDAR driver packets (``velodyne_msgs/VelodyneScan`` and other ``*Scan`` / ``*Packets`` packet
types, Ouster ``PacketMsg``, Livox ``CustomMsg``) are not decoded: a bag whose only LiDAR data they are is refused.

Records and conventions:

- Times are integer nanoseconds: ``log_time_ns`` is the bag's record time (when the recorder received the message),
  ``stamp_ns`` the header stamp (acquisition time), neither changed. Every iterator yields in record-time order (as
  ``rosbags`` merges the bag's index), one message at a time: the bag is never held in memory. ``index`` is a
  message's ordinal within its topic in that order.
- Each iterator (and :meth:`BagSource.camera_info`, :meth:`BagSource.extrinsic`) reads through a reader of its own,
  so :meth:`BagSource.scans` and :meth:`BagSource.images` may be consumed interleaved; :meth:`BagSource.records` is
  the one-pass way to get both in order.
- :class:`Scan`: ``xyz`` ``(N, 3)`` float32 metres in the LiDAR frame (``frame_id``), ``intensity`` ``(N,)`` float32
  (the ``intensity`` field cast, zeros without one), ``ring`` ``(N,)`` int16 (the ``ring`` field) or None without one;
  fields are read from the message's PointField layout (:mod:`pipeline.io.pointcloud2`), any datatype and byte order.
  Points with a NaN or infinite x, y or z are left out of all three arrays (``dropped_points`` counts them); an
  organised cloud comes back flat, row-major.
- :class:`EncodedImage`: ``data`` the encoded bytes and ``format`` ``"jpeg"`` or ``"png"``. A CompressedImage's bytes
  pass through unchanged (the format is read from the bytes' signature, not the message's ``format`` text; anything
  but JPEG or PNG is refused). A raw Image (``bgr8``, ``rgb8``, ``mono8``; rows read at ``step``) is encoded to PNG
  with OpenCV (lossless; ``mono8`` as a one-channel PNG, colour as BGR as OpenCV writes it).
- :class:`BagCameraInfo`: ``K`` (3, 3) float64 pixels and ``D`` the coefficients as written, with the distortion model
  as written (calibrate checks it is plumb_bob when it reads the drive); ROS 1's ``K``/``D`` and ROS 2's ``k``/``d``.
- :class:`StaticExtrinsic`: ``T_camera_lidar`` a 4x4 float64 mapping points of the LiDAR frame (the first scan's
  ``frame_id``) into the camera frame (the CameraInfo's ``frame_id``, else the first image's):
  ``p_camera = T_camera_lidar @ p_lidar`` (``T_a_b`` maps points of frame b into frame a, see
  :mod:`pipeline.core.geometry`), composed along the static tree (:mod:`pipeline.io.tf_tree`: through intermediate
  frames, either way along an edge, ``/`` prefixes ignored). The tree is every transform on ``/tf_static`` (any
  ``tf2_msgs/TFMessage`` topic whose name ends in ``tf_static``; a child published again replaces the earlier one)
  and, only when that joins no chain, the static edges of the other TFMessage topics (``/tf``; ROS 1's older
  ``tf/tfMessage`` too): an edge published at least twice whose transform never changes (every element within 1e-9
  of its first), ``/tf_static`` winning a child both give. No chain (or no transforms at all): None and a warning
  saying why.

Every failure the bag or the user causes is one :class:`BagError` line starting with the bag's path and naming the
topic and what was expected.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipeline.errors import InputError, first_line
from pipeline.io.image_headers import image_format_of
from pipeline.io.messages import ImageDecodeError, image_bgr, kind_of
from pipeline.io.pointcloud2 import cloud_to_array, finite_mask, xyz_float32
from pipeline.io.ros2_schemas import ns_from_time_msg
from pipeline.io.ros2_transforms import rigid_from_tf_message
from pipeline.io.tf_tree import TransformTreeError, lookup, normalise_frame

__all__ = [
    "EXTRA_HINT",
    "BagError",
    "BagTopic",
    "Scan",
    "EncodedImage",
    "BagCameraInfo",
    "StaticExtrinsic",
    "BagSource",
    "open_bag",
]

EXTRA_HINT = "pip install 'calibpipe[import]'"
"""How to install what reading bags needs (the ``rosbags`` package)."""

_STORAGE_SUFFIXES = (".db3", ".mcap")
_STATIC_TOLERANCE = 1e-9
_COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
_ROS1_TF = "tf/msg/tfMessage"  # ROS 1 before tf2: the same layout as tf2_msgs/TFMessage

_KIND_LABELS = {"cloud": "PointCloud2", "image": "Image/CompressedImage", "camera_info": "CameraInfo"}
_KIND_OPTIONS = {"cloud": "--lidar-topic", "image": "--image-topic", "camera_info": "--camera-info-topic"}

# Driver messages that carry LiDAR data other than as PointCloud2 (raw UDP packets, or a driver's own point format).
_PACKET_TYPES = frozenset({
    "velodyne_msgs/msg/VelodyneScan",
    "ouster_msgs/msg/PacketMsg",
    "ouster_sensor_msgs/msg/PacketMsg",
    "livox_ros_driver/msg/CustomMsg",
    "livox_ros_driver2/msg/CustomMsg",
    "hesai_ros_driver/msg/UdpFrame",
    "pandar_msgs/msg/PandarScan",
    "rslidar_msgs/msg/rslidarScan",
})
_PACKET_SUFFIXES = ("Scan", "Packets", "Packet", "PacketMsg")


class BagError(InputError):
    """A bag that cannot be read as asked (the message starts with the bag's path), or ``rosbags`` is missing."""


@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag: its message type (ROS 2 spelling, ``pkg/msg/Type``, for ROS 1 bags too; empty when its
    connections disagree), message count and kind (``cloud``, ``image``, ``camera_info``, ``transforms``,
    ``packets`` or ``other``)."""

    topic: str
    msgtype: str
    count: int
    kind: str


@dataclass(frozen=True, eq=False)
class Scan:
    """One LiDAR scan: finite points only, ``xyz`` (N, 3) float32 metres in ``frame_id``, ``intensity`` (N,)
    float32 (zeros without the field), ``ring`` (N,) int16 or None."""

    index: int
    log_time_ns: int
    stamp_ns: int
    frame_id: str
    xyz: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray | None
    dropped_points: int


@dataclass(frozen=True, eq=False)
class EncodedImage:
    """One camera frame as encoded bytes: ``format`` ``"jpeg"`` or ``"png"``; ``encoding`` the raw Image's encoding
    it was made from, or ``"compressed"`` when the bytes are the CompressedImage's own."""

    index: int
    log_time_ns: int
    stamp_ns: int
    frame_id: str
    data: bytes
    format: str
    encoding: str


@dataclass(frozen=True, eq=False)
class BagCameraInfo:
    """The first CameraInfo message: ``K`` (3, 3) float64, ``D`` as written, the distortion model as written."""

    topic: str
    stamp_ns: int
    frame_id: str
    width: int
    height: int
    distortion_model: str
    K: np.ndarray
    D: np.ndarray


@dataclass(frozen=True, eq=False)
class StaticExtrinsic:
    """``T_camera_lidar`` (4x4 float64, ``p_camera = T_camera_lidar @ p_lidar``) from the bag's static transforms,
    with the two frames and the topics whose transforms built the tree."""

    lidar_frame: str
    camera_frame: str
    T_camera_lidar: np.ndarray
    topics: tuple[str, ...]


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {first_line(exc)}"


def _rosbags(path: str) -> tuple[Any, Callable[[], Any]]:
    """``(AnyReader, a function giving the Humble typestore)``; :class:`BagError` naming the extra without rosbags."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        reason = first_line(exc)
        raise BagError(f"{path}: reading ROS bags needs the rosbags package ({reason}): {EXTRA_HINT}") from None
    return AnyReader, lambda: get_typestore(Stores.ROS2_HUMBLE)


def _is_packets(msgtype: str) -> bool:
    package, _, name = msgtype.rpartition("/")
    return msgtype in _PACKET_TYPES or (
        bool(package) and not package.startswith("sensor_msgs/") and name.endswith(_PACKET_SUFFIXES)
    )


def _kind(msgtype: str) -> str:
    if msgtype == _ROS1_TF:
        return "transforms"
    kind = kind_of(msgtype)
    return "packets" if kind == "other" and _is_packets(msgtype) else kind


def _is_static_topic(topic: str) -> bool:
    return topic.rstrip("/").endswith("tf_static")


def _bag_path(path: str) -> tuple[Path, str]:
    """``(the path rosbags opens, "ros1" or "ros2")``; :class:`BagError` for a path that is neither kind."""
    given = Path(path)
    expected = "expected a ROS 1 .bag file or a ROS 2 bag folder (with metadata.yaml)"
    if not given.exists():
        raise BagError(f"{path}: no such file or folder ({expected})")
    if given.is_dir():
        if not (given / "metadata.yaml").is_file():
            raise BagError(f"{path}: not a ROS 2 bag folder (no metadata.yaml); {expected}")
        return given, "ros2"
    if given.suffix == ".bag":
        return given, "ros1"
    if given.suffix in _STORAGE_SUFFIXES:
        folder = given.parent
        return (folder if (folder / "metadata.yaml").is_file() else given), "ros2"
    if given.name.endswith(".bag.active"):
        raise BagError(f"{path}: an unfinished ROS 1 recording; run `rosbag reindex` on it and rename it to .bag")
    raise BagError(f"{path}: {expected}, got a {given.suffix or 'suffix-less'} file")


def _field_column(points: np.ndarray, name: str) -> np.ndarray | None:
    """Field ``name`` of a structured point array (the message's byte order), one value per point, or None."""
    if name not in (points.dtype.names or ()):
        return None
    column = points[name]
    if column.ndim != 1:
        raise ValueError(f"field {name!r} has count {column.shape[1]}; expected one value per point")
    return column


def _ring_int16(column: np.ndarray) -> np.ndarray:
    ring = column.astype(np.int16)
    if column.size and not np.array_equal(ring, column):
        raise ValueError(f"field 'ring' ({column.dtype}) holds values that are not int16 "
                         f"(range {column.min()}..{column.max()})")
    return ring


class _ReaderPool:
    """Open rosbags readers of one bag: an iteration takes an idle one or opens another, and gives it back."""

    def __init__(self, path: str, bag_path: Path, any_reader: Any, default_typestore: Callable[[], Any]):
        self.path, self._bag_path = path, bag_path
        self._any_reader, self._default_typestore = any_reader, default_typestore
        self._typestore: Any = None
        self._idle: list[Any] = []
        self._busy: list[Any] = []
        self._closed = False

    def take(self) -> Any:
        if self._closed:
            raise ValueError(f"{self.path}: the bag is closed")
        if self._idle:
            reader = self._idle.pop()
        else:
            if self._typestore is None:
                self._typestore = self._default_typestore()
            try:
                reader = self._any_reader([self._bag_path], default_typestore=self._typestore)
                reader.open()
            except Exception as exc:  # whatever a damaged bag makes rosbags (or sqlite, lz4, bz2) raise
                raise BagError(f"{self.path}: cannot open the bag ({_hint(_reason(exc))})") from exc
        self._busy.append(reader)
        return reader

    def give_back(self, reader: Any) -> None:
        if reader in self._busy:
            self._busy.remove(reader)
            self._idle.append(reader)

    def close(self) -> None:
        self._closed = True
        readers, self._idle, self._busy = self._idle + self._busy, [], []
        for reader in readers:
            try:
                reader.close()
            except Exception:  # already closed, or a damaged file: nothing left to release
                pass


def _hint(reason: str) -> str:
    """The reason, with how to recover the usual damage (a recording that was killed or cut short)."""
    if "not indexed" in reason or "index looks damaged" in reason:
        return f"{reason}; an unfinished or truncated ROS 1 recording: `rosbag reindex` may recover it"
    if "end magic is invalid" in reason:
        return f"{reason}; a truncated MCAP file: `mcap recover` may recover it"
    return reason


class BagSource:
    """A bag opened for reading (a context manager); see the module docstring for the records and conventions.

    ``format`` is ``"ros1"`` or ``"ros2"``; ``topics`` lists every topic; ``lidar_topic``, ``image_topic`` and
    ``camera_info_topic`` are the topics read; ``warnings`` collects one-line notes as reading goes on."""

    def __init__(self, path: str, format: str, pool: _ReaderPool, topics: tuple[BagTopic, ...],
                 lidar_topic: str | None, image_topic: str | None, camera_info_topic: str | None):
        self.path = path
        self.format = format
        self.topics = topics
        self.warnings: list[str] = []
        self._pool = pool
        self._by_name = {info.topic: info for info in topics}
        self.lidar_topic = self._choose("cloud", lidar_topic)
        self.image_topic = self._choose("image", image_topic)
        self.camera_info_topic = self._choose("camera_info", camera_info_topic)
        self._camera_info: BagCameraInfo | None = None
        self._extrinsic: tuple[StaticExtrinsic | None] | None = None

    def __enter__(self) -> BagSource:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Close every reader this bag opened (idempotent); a read started later raises ``ValueError``."""
        self._pool.close()

    # ------------------------------------------------------------------ topics
    def _topic_list(self) -> str:
        listed = [f"{t.topic} ({t.msgtype or 'several types'}, {t.count} message{'' if t.count == 1 else 's'})"
                  for t in self.topics]
        return ", ".join(listed) or "none"

    def _packets_refusal(self, infos: Iterable[BagTopic]) -> str:
        listed = ", ".join(f"{t.topic} ({t.msgtype})" for t in infos)
        return (f"{self.path}: the LiDAR data is driver packets or driver-specific messages ({listed}), which are not "
                "decoded: replay the bag through the driver's point cloud node, record its sensor_msgs/PointCloud2 "
                "topic and import that bag")

    def _choose(self, kind: str, requested: str | None) -> str:
        label = _KIND_LABELS[kind]
        if requested is not None:
            info = self._by_name.get(requested)
            if info is None:
                raise BagError(f"{self.path}: no topic {requested!r} (expected a {label} topic); "
                               f"topics: {self._topic_list()}")
            if kind == "cloud" and info.kind == "packets":
                raise BagError(self._packets_refusal([info]))
            if info.kind != kind:
                raise BagError(f"{self.path}: topic {requested} holds {info.msgtype or 'several types'}, not {label}; "
                               f"topics: {self._topic_list()}")
            if info.count == 0:
                raise BagError(f"{self.path}: topic {requested} has no messages")
            return requested
        found = [info.topic for info in self.topics if info.kind == kind and info.count > 0]
        if len(found) == 1:
            return found[0]
        if found:
            raise BagError(f"{self.path}: {len(found)} {label} topics ({', '.join(found)}); "
                           f"choose one with {_KIND_OPTIONS[kind]}")
        packets = [info for info in self.topics if info.kind == "packets" and info.count > 0]
        if kind == "cloud" and packets:
            raise BagError(self._packets_refusal(packets))
        raise BagError(f"{self.path}: no {label} topic with messages; topics: {self._topic_list()}")

    # ------------------------------------------------------------------ messages
    def _read(self, topics: list[str]) -> Iterator[tuple[str, int, Any]]:
        """``(topic, log_time_ns, decoded message)`` of every message of ``topics``, in record-time order, through a
        reader of its own (given back when the iteration ends or is closed)."""
        reader = self._pool.take()
        messages = None
        try:
            connections = [c for c in reader.connections if c.topic in topics]
            if not connections:
                return
            messages = reader.messages(connections=connections)
            what = ", ".join(topics)
            while True:
                try:
                    connection, log_time, raw = next(messages)
                except StopIteration:
                    return
                except Exception as exc:  # a damaged chunk, page or record, whatever rosbags raises for it
                    raise BagError(f"{self.path}: cannot read topic(s) {what} ({_reason(exc)})") from exc
                try:
                    decoded = reader.deserialize(raw, connection.msgtype)
                except Exception as exc:  # malformed message bytes
                    raise BagError(f"{self.path}: a message of topic {connection.topic} ({connection.msgtype}) "
                                   f"logged at {log_time} ns does not deserialize ({_reason(exc)})") from exc
                yield connection.topic, int(log_time), decoded
        finally:
            if messages is not None:
                messages.close()
            self._pool.give_back(reader)

    def _first(self, topic: str) -> tuple[int, Any] | None:
        for _, log_time, decoded in self._read([topic]):
            return log_time, decoded
        return None

    def _header(self, topic: str, index: int, msg: Any) -> tuple[int, str]:
        try:
            return ns_from_time_msg(msg.header.stamp), str(msg.header.frame_id)  # ROS 1 too: sec/nanosec
        except (AttributeError, TypeError, ValueError) as exc:
            raise BagError(f"{self.path}: message {index} of topic {topic} has no header ({_reason(exc)})") from exc

    def _scan(self, index: int, log_time: int, msg: Any) -> Scan:
        stamp, frame_id = self._header(self.lidar_topic, index, msg)
        try:
            points = cloud_to_array(msg)
            finite = finite_mask(points)
            xyz = xyz_float32(points)
            intensity_column = _field_column(points, "intensity")
            ring_column = _field_column(points, "ring")
            intensity = (np.zeros(points.size, np.float32) if intensity_column is None
                         else intensity_column.astype(np.float32))
            ring = None if ring_column is None else _ring_int16(ring_column)
        except ValueError as exc:
            raise BagError(f"{self.path}: scan {index} of topic {self.lidar_topic}: {exc}") from exc
        dropped = int(finite.size - np.count_nonzero(finite))
        if dropped:
            xyz, intensity = xyz[finite], intensity[finite]
            ring = None if ring is None else ring[finite]
        return Scan(index, log_time, stamp, frame_id, xyz, intensity, ring, dropped)

    def _image(self, index: int, log_time: int, msg: Any, msgtype: str) -> EncodedImage:
        stamp, frame_id = self._header(self.image_topic, index, msg)
        what = f"{self.path}: image {index} of topic {self.image_topic}"
        if msgtype == _COMPRESSED_IMAGE:
            data = bytes(msg.data)
            image_format = image_format_of(data)
            if image_format is None:
                raise BagError(f"{what}: {len(data)} bytes of format {str(msg.format)!r} are neither JPEG nor PNG")
            return EncodedImage(index, log_time, stamp, frame_id, data, image_format, "compressed")
        encoding = str(msg.encoding)
        try:
            bgr = image_bgr(msg, "sensor_msgs/Image")
        except ImageDecodeError as exc:
            raise BagError(f"{what}: {exc}") from exc
        pixels = np.ascontiguousarray(bgr[..., 0]) if encoding == "mono8" else bgr
        ok, png = cv2.imencode(".png", pixels)
        if not ok:
            raise BagError(f"{what}: OpenCV cannot encode its {encoding} {bgr.shape[1]}x{bgr.shape[0]} pixels as PNG")
        return EncodedImage(index, log_time, stamp, frame_id, png.tobytes(), "png", encoding)

    # ------------------------------------------------------------------ public reads
    def scans(self) -> Iterator[Scan]:
        """Every scan of the LiDAR topic, in record-time order."""
        for index, (_, log_time, msg) in enumerate(self._read([self.lidar_topic])):
            yield self._scan(index, log_time, msg)

    def images(self) -> Iterator[EncodedImage]:
        """Every image of the image topic, in record-time order."""
        msgtype = self._by_name[self.image_topic].msgtype
        for index, (_, log_time, msg) in enumerate(self._read([self.image_topic])):
            yield self._image(index, log_time, msg, msgtype)

    def records(self) -> Iterator[Scan | EncodedImage]:
        """Every scan and image, merged in record-time order, in one pass over the bag."""
        msgtype = self._by_name[self.image_topic].msgtype
        counts = {self.lidar_topic: 0, self.image_topic: 0}
        for topic, log_time, msg in self._read([self.lidar_topic, self.image_topic]):
            index = counts[topic]
            counts[topic] += 1
            if topic == self.lidar_topic:
                yield self._scan(index, log_time, msg)
            else:
                yield self._image(index, log_time, msg, msgtype)

    def camera_info(self) -> BagCameraInfo:
        """The first message of the CameraInfo topic (read once)."""
        if self._camera_info is not None:
            return self._camera_info
        first = self._first(self.camera_info_topic)
        if first is None:
            raise BagError(f"{self.path}: topic {self.camera_info_topic} has no messages")
        msg = first[1]
        stamp, frame_id = self._header(self.camera_info_topic, 0, msg)
        K, D = (msg.k, msg.d) if hasattr(msg, "k") else (msg.K, msg.D)  # ROS 2 / ROS 1 field names
        K = np.asarray(K, dtype=np.float64)
        if K.size != 9:
            raise BagError(f"{self.path}: camera info on {self.camera_info_topic}: K has {K.size} values, expected 9")
        self._camera_info = BagCameraInfo(self.camera_info_topic, stamp, frame_id, int(msg.width), int(msg.height),
                                          str(msg.distortion_model), K.reshape(3, 3),
                                          np.asarray(D, dtype=np.float64).reshape(-1))
        return self._camera_info

    def _transform_edges(self, topic: str) -> Iterator[tuple[str, str, np.ndarray]]:
        for index, (_, _, msg) in enumerate(self._read([topic])):
            try:
                edges = rigid_from_tf_message(msg)
            except (AttributeError, TypeError, ValueError) as exc:
                raise BagError(f"{self.path}: message {index} of topic {topic}: {_reason(exc)}") from exc
            for parent, child, T, _ in edges:
                yield parent, child, T

    def _static_edges_of(self, topic: str) -> list[tuple[str, str, np.ndarray]]:
        """The edges of a /tf topic published at least twice whose transform never changes."""
        first: dict[tuple[str, str], np.ndarray] = {}
        count: dict[tuple[str, str], int] = {}
        moving: set[tuple[str, str]] = set()
        for parent, child, T in self._transform_edges(topic):
            key = (normalise_frame(parent), normalise_frame(child))
            if key in moving:
                continue
            if key not in first:
                first[key], count[key] = T, 1
            elif np.max(np.abs(T - first[key])) > _STATIC_TOLERANCE:
                moving.add(key)
            else:
                count[key] += 1
        return [(parent, child, T) for (parent, child), T in first.items()
                if (parent, child) not in moving and count[(parent, child)] >= 2]

    def _frames(self) -> tuple[str, str] | None:
        """``(lidar frame, camera frame)``, or None (and a warning) when one is empty."""
        first_scan = self._first(self.lidar_topic)
        lidar = "" if first_scan is None else self._header(self.lidar_topic, 0, first_scan[1])[1]
        camera = self.camera_info().frame_id
        if not camera:
            first_image = self._first(self.image_topic)
            camera = "" if first_image is None else self._header(self.image_topic, 0, first_image[1])[1]
        if not lidar or not camera:
            which = f"topic {self.lidar_topic}" if not lidar else f"topics {self.camera_info_topic}/{self.image_topic}"
            self.warnings.append(f"{self.path}: {which} gives no frame_id, so no extrinsic can be looked up in the "
                                 "tf tree; the importer needs --initial FILE")
            return None
        return lidar, camera

    def extrinsic(self) -> StaticExtrinsic | None:
        """``T_camera_lidar`` from the bag's static transforms (read once), or None with a warning saying why."""
        if self._extrinsic is None:
            self._extrinsic = (self._look_up_extrinsic(),)
        return self._extrinsic[0]

    def _chain(self, edges: list[tuple[str, str, np.ndarray]], lidar: str, camera: str) -> np.ndarray | None:
        """``T_camera_lidar`` through ``edges``, or None when no chain joins the frames (the tree's notes kept only
        when it does, so a second look-up with more edges does not repeat them)."""
        notes: list[str] = []
        try:
            T = lookup(edges, camera, lidar, notes)
        except TransformTreeError:
            return None
        self.warnings.extend(notes)
        return T

    def _look_up_extrinsic(self) -> StaticExtrinsic | None:
        frames = self._frames()
        if frames is None:
            return None
        lidar, camera = frames
        tf_topics = [t.topic for t in self.topics if t.kind == "transforms" and t.count > 0]
        static_topics = [t for t in tf_topics if _is_static_topic(t)]
        other_topics = [t for t in tf_topics if not _is_static_topic(t)]
        static_edges = [edge for topic in static_topics for edge in self._transform_edges(topic)]
        T = self._chain(static_edges, lidar, camera) if static_edges else None
        if T is not None:
            return StaticExtrinsic(lidar, camera, T, tuple(static_topics))
        edges, used = static_edges, static_topics
        if other_topics:
            from_other = {topic: self._static_edges_of(topic) for topic in other_topics}
            used = [t for t in other_topics if from_other[t]] + static_topics
            edges = [edge for topic in other_topics for edge in from_other[topic]] + static_edges  # tf_static last
        if not edges:
            self.warnings.append(f"{self.path}: no static transforms (on /tf_static, or unchanging on /tf); the "
                                 "LiDAR-camera extrinsic must come from --initial FILE")
            return None
        T = self._chain(edges, lidar, camera)
        if T is None:
            frames_seen = sorted({normalise_frame(f) for parent, child, _ in edges for f in (parent, child)})
            self.warnings.append(f"{self.path}: no chain of static transforms joins {normalise_frame(lidar)!r} to "
                                 f"{normalise_frame(camera)!r} (frames: {', '.join(frames_seen)}); the LiDAR-camera "
                                 "extrinsic must come from --initial FILE")
            return None
        return StaticExtrinsic(lidar, camera, T, tuple(used))


def open_bag(path: str | os.PathLike, lidar_topic: str | None = None, image_topic: str | None = None,
             camera_info_topic: str | None = None) -> BagSource:
    """Open a ROS 1 ``.bag`` or a ROS 2 bag folder and choose its topics (the options as calibrate's
    ``--lidar-topic``, ``--image-topic``, ``--camera-info-topic``); :class:`BagError` when rosbags is missing, the bag
    does not open, or a topic is missing, ambiguous or of the wrong kind."""
    path = os.fspath(path)
    any_reader, default_typestore = _rosbags(path)
    bag_path, format = _bag_path(path)
    pool = _ReaderPool(path, bag_path, any_reader, default_typestore)
    try:
        reader = pool.take()
        try:
            topics = tuple(
                BagTopic(name, info.msgtype or "", int(info.msgcount), _kind(info.msgtype) if info.msgtype else "other")
                for name, info in sorted(reader.topics.items())
            )
        except Exception as exc:  # a damaged index that opened but does not list
            raise BagError(f"{path}: cannot list the bag's topics ({_reason(exc)})") from exc
        pool.give_back(reader)
        return BagSource(path, format, pool, topics, lidar_topic, image_topic, camera_info_topic)
    except BaseException:
        pool.close()
        raise
