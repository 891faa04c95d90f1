"""Read logged drives (MCAP) into calibpipe's records, without a ROS install.

Three profiles are read into one set of records (the per-message work is in :mod:`pipeline.io.messages`):

- ROS 2 (rosbag2): message encoding ``cdr``, ``ros2msg`` schemas named ``sensor_msgs/msg/PointCloud2`` etc.;
- ROS 1: message encoding ``ros1``, ``ros1msg`` schemas named ``sensor_msgs/PointCloud2`` etc.;
- Foxglove: message encoding ``protobuf``, schemas ``foxglove.PointCloud``, ``foxglove.CompressedImage``,
  ``foxglove.RawImage``, ``foxglove.CameraCalibration``, ``foxglove.FrameTransform(s)``.

A topic's kind (``cloud``, ``image``, ``camera_info``, ``transforms`` or ``other``) follows from its schema name.
``inventory.topics`` lists every topic sorted by name; ``inventory.profile`` is the MCAP header's profile (``ros2``,
``ros1``, or empty, as Foxglove writers leave it).

Records and conventions:

- Times are integer nanoseconds. ``log_time_ns`` is the MCAP log time (when the recorder received the message);
  ``stamp_ns`` is the header stamp (sensor acquisition time; 0 when the driver wrote none), the clock to pair
  scans with images on. Neither is changed.
- A message's ``index`` is its ordinal within its topic in log-time order (ties in file order), the order
  :meth:`DriveReader.stamps` lists them in; :meth:`DriveReader.clouds` and :meth:`DriveReader.images` take
  those ordinals.
- :class:`Cloud` ``xyz``: ``(n, 3)`` float32, metres, in the LiDAR frame (the message's ``frame_id``), the
  message's float32 values bit for bit (other types cast; a foxglove cloud's ``pose`` applied), only points whose
  x, y and z are finite (``dropped_points`` counts the others).
- :class:`CameraImage` ``bgr``: ``(h, w, 3)`` uint8, BGR channel order (OpenCV's).
- :class:`CameraIntrinsics`: ``K`` (3, 3) float64 pixels, ``D`` the 5 plumb_bob coefficients
  ``[k1, k2, p1, p2, k3]``; the camera frame is the optical frame (x right, y down, z forward).
- Static transforms: ``(parent, child, T_parent_child)``, ``T_parent_child`` a 4x4 float64 mapping points in the
  child frame into the parent frame (``p_parent = T_parent_child @ p_child``, see :mod:`pipeline.core.geometry`).

How a file is read, and how a truncated one is recovered: :mod:`pipeline.io.mcap_index`.

Every failure the file or the user causes raises :class:`DriveError`, one line starting with the file path and
naming the topic and what was expected. Problems that leave the rest readable (truncation, an image that does not
decode) are one-line entries in :attr:`DriveReader.warnings`.
"""

from __future__ import annotations

import os
from bisect import bisect_left
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from mcap.decoder import DecoderFactory
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from pipeline.core.camera import PinholeCamera, plumb_bob_coefficients
from pipeline.io.mcap_index import (
    UNREADABLE,
    DriveError,
    DriveIndex,
    IndexedReader,
    describe_error,
    open_mcap,
    read_index,
)
from pipeline.io.messages import (
    FAMILIES,
    KINDS,
    ImageDecodeError,
    cloud_xyz,
    image_bgr,
    intrinsics,
    kind_of,
    message_type,
    stamp_and_frame,
    transforms,
)
from pipeline.io.pointcloud2_cdr import PointCloud2Factory

__all__ = [
    "DriveError",
    "TopicInfo",
    "DriveInventory",
    "Stamp",
    "Cloud",
    "CameraImage",
    "CameraIntrinsics",
    "DriveReader",
]


_KIND_LABELS = {
    "cloud": "PointCloud2/PointCloud",
    "image": "Image/CompressedImage/RawImage",
    "camera_info": "CameraInfo/CameraCalibration",
    "transforms": "TFMessage/FrameTransform",
}
_KIND_OPTIONS = {"cloud": "--lidar-topic", "image": "--image-topic", "camera_info": "--camera-info-topic"}
_STAMPED_KINDS = ("cloud", "image", "camera_info")

MessageTuple = tuple[Schema | None, Channel, Message]


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a drive: its schema name, message encoding, message count and kind."""

    topic: str
    schema: str
    message_encoding: str
    count: int
    kind: str


@dataclass(frozen=True)
class DriveInventory:
    """What a drive holds. ``start_ns``/``end_ns`` are the first and last log times (None without messages)."""

    path: str
    size_bytes: int
    profile: str
    start_ns: int | None
    end_ns: int | None
    duration_s: float
    topics: tuple[TopicInfo, ...]
    truncated: str | None


@dataclass(frozen=True)
class Stamp:
    """Index record of one message: ordinal within its topic, log time, header stamp and frame."""

    index: int
    log_time_ns: int
    stamp_ns: int
    frame_id: str


@dataclass(frozen=True, eq=False)
class Cloud:
    """One LiDAR scan: ``xyz`` (n, 3) float32 metres in the LiDAR frame, finite points only."""

    stamp: Stamp
    xyz: np.ndarray
    dropped_points: int


@dataclass(frozen=True, eq=False)
class CameraImage:
    """One camera frame: ``bgr`` (h, w, 3) uint8."""

    stamp: Stamp
    bgr: np.ndarray


@dataclass(frozen=True, eq=False)
class CameraIntrinsics:
    """A camera's calibration from its first CameraInfo / CameraCalibration message (plumb_bob)."""

    topic: str
    frame_id: str
    width: int
    height: int
    model: str
    K: np.ndarray
    D: np.ndarray

    def camera(self) -> PinholeCamera:
        """The :class:`PinholeCamera` of these intrinsics."""
        return PinholeCamera(self.K, self.D, self.width, self.height)


def _topic_infos(path: str, index: DriveIndex, warnings: list[str]) -> tuple[TopicInfo, ...]:
    channels_by_topic: dict[str, list[Channel]] = {}
    for channel in sorted(index.summary.channels.values(), key=lambda c: c.id):
        channels_by_topic.setdefault(channel.topic, []).append(channel)
    infos = []
    for topic in sorted(channels_by_topic):
        channels = channels_by_topic[topic]
        schemas = sorted({_schema_name(index.summary, c) for c in channels})
        encodings = sorted({c.message_encoding for c in channels})
        schema = " | ".join(schemas)
        kind = kind_of(schema) if len(schemas) == 1 else "other"
        if len(schemas) > 1:
            warnings.append(f"{path}: topic {topic} has channels of several schemas ({schema}); it is not read")
        count = sum(index.channel_counts.get(c.id, 0) for c in channels)
        infos.append(TopicInfo(topic, schema, " | ".join(encodings), count, kind))
    return tuple(infos)


def _schema_name(summary: Summary, channel: Channel) -> str:
    schema = summary.schemas.get(channel.schema_id)
    return schema.name if schema is not None else ""


class DriveReader:
    """A drive MCAP opened for reading (a context manager); see the module docstring for records and conventions.

    ``inventory`` describes the file; ``warnings`` collects one-line warnings (truncation, images that do not
    decode, ...) as reading goes on."""

    def __init__(self, path: str | os.PathLike):
        self.path = os.fspath(path)
        self.warnings: list[str] = []
        self._file = open_mcap(self.path)
        try:
            size = os.fstat(self._file.fileno()).st_size
            index = read_index(self._file, self.path, size)
            self._reader = IndexedReader(self._file, index.summary)
        except BaseException:
            self._file.close()
            raise
        self.warnings.extend(index.warnings)
        topics = _topic_infos(self.path, index, self.warnings)
        start, end = index.start_ns, index.end_ns
        self.inventory = DriveInventory(
            path=self.path,
            size_bytes=size,
            profile=index.profile,
            start_ns=start,
            end_ns=end,
            duration_s=(end - start) / 1e9 if start is not None and end is not None else 0.0,
            topics=topics,
            truncated=index.truncated,
        )
        self._topics = {info.topic: info for info in topics}
        ros2 = Ros2DecoderFactory()
        self._factories: list[DecoderFactory] = [
            PointCloud2Factory(ros2),  # PointCloud2 without copying the points (pipeline/io/pointcloud2_cdr.py)
            ros2,
            Ros1DecoderFactory(),
            ProtobufDecoderFactory(),
        ]
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._log_times: dict[str, list[int]] = {}

    def __enter__(self) -> DriveReader:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Close the file (idempotent)."""
        self._file.close()

    # ------------------------------------------------------------------ topics
    def _topic_list(self) -> str:
        listed = [
            f"{t.topic} ({t.schema}, {t.count} message{'' if t.count == 1 else 's'})" for t in self.inventory.topics
        ]
        return ", ".join(listed) or "none"

    def _topic(self, topic: str, kinds: tuple[str, ...]) -> TopicInfo:
        info = self._topics.get(topic)
        expected = " or ".join(_KIND_LABELS[kind] for kind in kinds)
        if info is None:
            raise DriveError(
                f"{self.path}: no topic {topic!r} (expected a {expected} topic); topics: {self._topic_list()}"
            )
        if info.kind not in kinds:
            raise DriveError(
                f"{self.path}: topic {topic} holds {info.schema or 'schemaless messages'}, not {expected}; "
                f"topics: {self._topic_list()}"
            )
        return info

    def topic_for(self, kind: str, requested: str | None = None, option: str | None = None) -> str:
        """The topic of ``kind`` to read: ``requested`` after checking it exists and is of that kind, else the
        single topic of that kind that has messages. Raises :class:`DriveError` listing the topics when there is
        none or several (naming ``option`` as the way to choose one; calibrate's command-line option by default)."""
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {list(KINDS)}, got {kind!r}")
        if requested is not None:
            return self._topic(requested, (kind,)).topic
        found = [info.topic for info in self.inventory.topics if info.kind == kind and info.count > 0]
        if len(found) == 1:
            return found[0]
        label = _KIND_LABELS[kind]
        if not found:
            raise DriveError(f"{self.path}: no {label} topic with messages; topics: {self._topic_list()}")
        option = option or _KIND_OPTIONS.get(kind, "an explicit topic")
        raise DriveError(f"{self.path}: {len(found)} {label} topics ({', '.join(found)}); choose one with {option}")

    # ------------------------------------------------------------------ messages
    def _messages(self, topic: str, **window: int) -> Iterator[MessageTuple]:
        try:
            yield from self._reader.iter_messages(topics=[topic], log_time_order=True, **window)
        except UNREADABLE as exc:
            raise DriveError(f"{self.path}: cannot read topic {topic} ({describe_error(exc)})") from exc

    def _selected(self, info: TopicInfo, indices: Iterable[int]) -> Iterator[tuple[int, MessageTuple]]:
        """``(index, message)`` of the given ordinals, ascending; checks them before the first one is read."""
        wanted = sorted({int(i) for i in indices})
        if wanted and (wanted[0] < 0 or wanted[-1] >= info.count):
            bad = wanted[0] if wanted[0] < 0 else wanted[-1]
            raise IndexError(f"{self.path}: topic {info.topic} has {info.count} messages; no index {bad}")
        return self._iter_selected(info.topic, wanted)

    def _iter_selected(self, topic: str, wanted: list[int]) -> Iterator[tuple[int, MessageTuple]]:
        if not wanted:
            return
        log_times = self._log_times.get(topic)
        first, window = 0, {}
        if log_times is not None:  # read only the chunks of the requested span
            window = {"starting_at": log_times[wanted[0]], "ending_at": log_times[wanted[-1]]}
            first = bisect_left(log_times, window["starting_at"])
        targets = iter(wanted)
        target = next(targets)
        for index, item in enumerate(self._messages(topic, **window), start=first):
            if index == target:
                yield index, item
                target = next(targets, None)
                if target is None:
                    return
        raise DriveError(f"{self.path}: topic {topic} ended before its message {target}")

    def _decoder(self, topic: str, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        decoder = self._decoders.get(channel.id)
        if decoder is not None:
            return decoder
        what = (
            f"topic {topic} (schema {schema.name!r}, schema encoding {schema.encoding!r}, "
            f"message encoding {channel.message_encoding!r})"
            if schema is not None
            else f"topic {topic} (no schema, message encoding {channel.message_encoding!r})"
        )
        for factory in self._factories:
            try:
                decoder = factory.decoder_for(channel.message_encoding, schema)
            except Exception as exc:  # a schema text the decoder library cannot parse, whatever it raises
                raise DriveError(f"{self.path}: cannot parse the schema of {what}: {describe_error(exc)}") from exc
            if decoder is not None:
                self._decoders[channel.id] = decoder
                return decoder
        raise DriveError(
            f"{self.path}: cannot decode {what}; supported: ros2msg/cdr, ros1msg/ros1 and protobuf/protobuf"
        )

    def _decode(self, topic: str, index: int, item: MessageTuple) -> tuple[Any, str, str]:
        """``(decoded message, message type, family)`` of one message."""
        schema, channel, message = item
        decoder = self._decoder(topic, schema, channel)
        try:
            decoded = decoder(message.data)
        except Exception as exc:  # malformed message bytes, whatever the decoder library raises
            raise DriveError(
                f"{self.path}: message {index} of topic {topic} (schema {schema.name!r}) does not decode: "
                f"{describe_error(exc)}"
            ) from exc
        return decoded, message_type(schema.name), FAMILIES[channel.message_encoding]

    def _stamp(self, topic: str, index: int, item: MessageTuple, decoded: Any, family: str) -> Stamp:
        try:
            stamp_ns, frame_id = stamp_and_frame(decoded, family)
        except (AttributeError, ValueError) as exc:
            raise DriveError(
                f"{self.path}: message {index} of topic {topic} has no header: {describe_error(exc)}"
            ) from exc
        return Stamp(index, item[2].log_time, stamp_ns, frame_id)

    # ------------------------------------------------------------------ public reads
    def log_times(self, topic: str) -> list[int]:
        """The log time of every message of ``topic``, in log-time order, read from the records without decoding
        them; kept, so later reads by ordinal (:meth:`clouds`, :meth:`images`) go to the chunks that hold them."""
        known = self._log_times.get(topic)
        if known is None:
            known = self._log_times[topic] = [message.log_time for _, _, message in self._messages(topic)]
        return known

    def stamps(self, topic: str) -> list[Stamp]:
        """The index record of every message of a cloud, image or camera-info topic, in log-time order."""
        self._topic(topic, _STAMPED_KINDS)
        out = []
        for index, item in enumerate(self._messages(topic)):
            decoded, _, family = self._decode(topic, index, item)
            out.append(self._stamp(topic, index, item, decoded, family))
        self._log_times[topic] = [stamp.log_time_ns for stamp in out]
        return out

    def clouds(self, topic: str, indices: Iterable[int]) -> Iterator[Cloud]:
        """The clouds of the given ordinals of a cloud topic, in ascending order (duplicates read once)."""
        selected = self._selected(self._topic(topic, ("cloud",)), indices)
        return (self._cloud(topic, index, item) for index, item in selected)

    def _cloud(self, topic: str, index: int, item: MessageTuple) -> Cloud:
        decoded, type_name, family = self._decode(topic, index, item)
        stamp = self._stamp(topic, index, item, decoded, family)
        try:
            xyz, dropped = cloud_xyz(decoded, type_name)
        except ValueError as exc:
            raise DriveError(f"{self.path}: cloud {index} of topic {topic}: {exc}") from exc
        return Cloud(stamp, xyz, dropped)

    def images(self, topic: str, indices: Iterable[int]) -> Iterator[CameraImage | None]:
        """The images of the given ordinals of an image topic, in ascending order; None (and a warning naming the
        topic, index and reason) for an image whose pixels do not decode."""
        selected = self._selected(self._topic(topic, ("image",)), indices)
        return (self._image(topic, index, item) for index, item in selected)

    def _image(self, topic: str, index: int, item: MessageTuple) -> CameraImage | None:
        decoded, type_name, family = self._decode(topic, index, item)
        stamp = self._stamp(topic, index, item, decoded, family)
        try:
            return CameraImage(stamp, image_bgr(decoded, type_name))
        except ImageDecodeError as exc:
            self.warnings.append(f"{self.path}: image {index} of topic {topic} does not decode: {exc}")
            return None

    def camera_info(self, topic: str) -> CameraIntrinsics:
        """The intrinsics of the first message of a camera-info topic. Raises :class:`DriveError` for a distortion
        model other than plumb_bob, a K that is all zero or that is not a pinhole camera."""
        info = self._topic(topic, ("camera_info",))
        if info.count == 0:
            raise DriveError(f"{self.path}: topic {topic} has no messages")
        ((index, item),) = self._selected(info, [0])
        decoded, _, family = self._decode(topic, index, item)
        what = f"{self.path}: camera info on {topic}"
        try:
            frame_id, width, height, model, K, D = intrinsics(decoded, family)
            D5 = plumb_bob_coefficients(model, D)
        except ValueError as exc:
            raise DriveError(f"{what}: {exc}") from exc
        if not K.any():
            raise DriveError(f"{what}: K is all zero (the camera is not calibrated)")
        result = CameraIntrinsics(topic, frame_id, width, height, "plumb_bob", K, D5)
        try:
            result.camera()
        except ValueError as exc:
            raise DriveError(f"{what}: not a pinhole camera ({exc})") from exc
        return result

    def _static_topics(self) -> list[str]:
        return [
            info.topic
            for info in self.inventory.topics
            if info.kind == "transforms" and (info.schema.startswith("foxglove.") or info.topic == "/tf_static")
        ]

    def last_static_log_time_ns(self) -> int | None:
        """Log time of the last static transform message (every topic :meth:`static_transforms` reads); None when
        there is none."""
        times = [item[2].log_time for name in self._static_topics() for item in self._messages(name)]
        return max(times) if times else None

    def static_transforms(self, topic: str | None = None) -> list[tuple[str, str, np.ndarray]]:
        """``(parent, child, T_parent_child)`` of the static transforms, one per child frame (a message logged later
        replaces an earlier one for the same child, as tf2 does), in log-time order of first appearance.

        ``topic`` None reads every ROS ``/tf_static`` topic and every foxglove FrameTransform(s) topic; [] when there
        is none."""
        topics = [self._topic(topic, ("transforms",)).topic] if topic is not None else self._static_topics()
        logged: list[tuple[int, str, str, np.ndarray]] = []
        for name in topics:
            for index, item in enumerate(self._messages(name)):
                decoded, type_name, family = self._decode(name, index, item)
                try:
                    items = transforms(decoded, type_name, family)
                except ValueError as exc:
                    raise DriveError(f"{self.path}: message {index} of topic {name}: {exc}") from exc
                logged += [(item[2].log_time, parent, child, T) for parent, child, T, _ in items]
        latest: dict[str, tuple[str, np.ndarray]] = {}
        for _, parent, child, T in sorted(logged, key=lambda entry: entry[0]):  # stable: message order on ties
            latest[child] = (parent, T)
        return [(parent, child, T) for child, (parent, T) in latest.items()]
