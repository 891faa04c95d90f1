"""Fast decoding of ROS 2 ``sensor_msgs/msg/PointCloud2`` messages (CDR) without copying the point bytes.

mcap_ros2's generic decoder builds every nested message field by field and copies ``data`` into a new ``bytes``; for
a cloud that is most of the cost of reading it once the chunk is decompressed (an uncompressed rosbag2 file, the
recorder's default, makes it visible: reading a cloud took 2.6x mcap's raw iteration). :class:`PointCloud2Factory`
is an mcap decoder factory that handles only that one schema and returns the message with ``data`` as a read-only
``memoryview`` into the message buffer; every other schema falls through to the next factory.

CDR as ROS 2 writes it (rmw_fastrtps, XCDR1 "plain" CDR): a 4-byte encapsulation header (``00 01 00 00`` = little
endian), then the fields in ``.msg`` order, each primitive aligned to its own size counted from the end of the
header; a string is a uint32 length (including the terminating NUL) and the bytes; a sequence is a uint32 count and
the elements. Big-endian payloads (``00 00``), rare in practice, are handed to the generic decoder.

Layout decoded (``PointCloud2``): ``header {stamp {int32 sec, uint32 nanosec}, string frame_id}, uint32 height,
uint32 width, PointField[] fields {string name, uint32 offset, uint8 datatype, uint32 count}, bool is_bigendian,
uint32 point_step, uint32 row_step, uint8[] data, bool is_dense``. The result is a tree of
:class:`types.SimpleNamespace` with those attribute names, so :mod:`pipeline.io.pointcloud2` reads it as it reads
mcap_ros2's objects. A payload that does not parse (truncated, lengths past the end) raises ``ValueError``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

from mcap.decoder import DecoderFactory
from mcap.records import Schema

__all__ = ["SCHEMA_NAME", "PointCloud2Factory", "decode_pointcloud2"]

SCHEMA_NAME = "sensor_msgs/msg/PointCloud2"
_LITTLE_ENDIAN = b"\x00\x01"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


class _Cursor:
    """Reads little-endian CDR primitives from ``buffer`` with alignment counted from ``origin``."""

    def __init__(self, buffer: memoryview, origin: int) -> None:
        self.buffer, self.origin, self.pos = buffer, origin, origin

    def _align(self, size: int) -> None:
        self.pos += -(self.pos - self.origin) % size

    def _take(self, size: int) -> memoryview:
        end = self.pos + size
        if end > len(self.buffer):
            raise ValueError(f"PointCloud2 CDR payload ends at byte {len(self.buffer)}, a field needs byte {end}")
        view = self.buffer[self.pos:end]
        self.pos = end
        return view

    def u32(self) -> int:
        self._align(4)
        return _U32.unpack(self._take(4))[0]

    def u8(self) -> int:
        return self._take(1)[0]

    def stamp(self) -> tuple[int, int]:
        self._align(4)
        return _STAMP.unpack(self._take(8))

    def string(self) -> str:
        length = self.u32()
        raw = bytes(self._take(length))
        return raw[:-1].decode() if raw.endswith(b"\x00") else raw.decode()

    def octets(self) -> memoryview:
        return self._take(self.u32())


def decode_pointcloud2(payload: bytes | memoryview) -> SimpleNamespace:
    """A little-endian CDR ``PointCloud2`` payload as attributes; ``data`` is a view into ``payload``."""
    buffer = memoryview(payload)
    if len(buffer) < 4 or bytes(buffer[:2]) != _LITTLE_ENDIAN:
        raise ValueError("not a little-endian CDR payload")
    c = _Cursor(buffer, 4)
    sec, nanosec = c.stamp()
    header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id=c.string())
    height, width = c.u32(), c.u32()
    fields = []
    for _ in range(c.u32()):
        name = c.string()
        offset = c.u32()
        datatype = c.u8()
        fields.append(SimpleNamespace(name=name, offset=offset, datatype=datatype, count=c.u32()))
    is_bigendian = bool(c.u8())
    point_step, row_step = c.u32(), c.u32()
    data = c.octets()
    is_dense = bool(c.u8())
    return SimpleNamespace(header=header, height=height, width=width, fields=fields, is_bigendian=is_bigendian,
                           point_step=point_step, row_step=row_step, data=data.toreadonly(), is_dense=is_dense)


class PointCloud2Factory(DecoderFactory):
    """Decodes ``sensor_msgs/msg/PointCloud2`` (cdr) with :func:`decode_pointcloud2`, big-endian payloads with
    ``fallback``'s decoder; any other schema is left to the next factory (``None``)."""

    def __init__(self, fallback: DecoderFactory) -> None:
        self._fallback = fallback

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg" or schema.name != SCHEMA_NAME:
            return None
        generic = self._fallback.decoder_for(message_encoding, schema)

        def decode(payload: bytes) -> Any:
            if bytes(payload[:2]) != _LITTLE_ENDIAN and generic is not None:
                return generic(payload)
            return decode_pointcloud2(payload)

        return decode
