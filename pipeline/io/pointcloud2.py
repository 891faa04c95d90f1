"""``sensor_msgs/PointCloud2`` <-> numpy structured arrays, for any field layout.

A PointCloud2 is a byte buffer described by its ``fields`` list (``name``, byte ``offset`` inside a point,
``datatype``, ``count``), ``point_step`` (bytes per point), ``row_step`` (bytes per row), ``height`` x
``width`` points and ``is_bigendian``. This module turns that description into one numpy structured dtype
and views the buffer through it, so no per-point Python ever runs and every layout a driver can produce
is read the same way. Never hard-code a layout when reading: build the dtype from ``fields``.

PointField datatypes (the ROS numbering; foxglove's ``PackedElementField`` numbers differently):

    INT8=1  UINT8=2  INT16=3  UINT16=4  INT32=5  UINT32=6  FLOAT32=7  FLOAT64=8

- ``count > 1`` becomes a subarray field of shape ``(count,)``; ``count == 0`` (written by some drivers)
  is read as 1. Any other datatype raises ``ValueError`` naming the field.
- Endianness: every multi-byte field is read little-endian (``<``), or big-endian (``>``) when
  ``is_bigendian``. Arrays keep the message's byte order; :func:`xyz_float32` returns native float32.
- ``point_step`` is the dtype's ``itemsize``: padding between and after fields is skipped, and fields may
  be unaligned (numpy reads an f8 at offset 18 fine). A field that runs past ``point_step`` is an error.
- ``row_step``: when ``row_step == width * point_step`` (or ``height <= 1``) the points are one
  ``np.frombuffer`` view of the message bytes (zero copy, read-only). When rows are padded
  (``row_step > width * point_step``) the rows are read through a strided view and copied once into a
  compact ``(height * width,)`` array. ``row_step < width * point_step`` with ``height > 1`` is an error.
- Organised clouds (``height > 1``, e.g. Ouster 128 x 2048) come back flat, row-major: point ``(r, c)`` is
  index ``r * width + c``; reshape to ``(height, width)`` if you need the grid.
- Invalid points: with ``is_dense = False`` a driver writes NaN coordinates; keep them in the array and
  drop them with :func:`finite_mask`. (Some drivers, Ouster among them, write ``(0, 0, 0)`` for "no
  return" instead; that is a valid float and not masked here.)

Layouts of real drivers (offset:type, as each driver's point struct declares it and as its PointCloud2 ``fields``
list it):

- Velodyne ``PointcloudXYZIRT``: x0 y4 z8 intensity12 f32, ring16 u16, time18 f32; point_step 22, packed
  (:data:`VELODYNE_XYZIRT`).
- Ouster ``ouster_ros::Point`` (PCL, EIGEN_ALIGN16): x0 y4 z8 f32 (pad 12-15), intensity16 f32, t20 u32,
  reflectivity24 u16, ring26 u16, ambient28 u16, range32 u32; point_step 48 (:data:`OUSTER_POINT`).
- Livox ``livox_ros_driver2`` xfer_format 0: x y z intensity f32, tag16 u8, line17 u8, timestamp18 f64;
  point_step 26, unaligned.
- Hesai ``HesaiLidar_ROS_2.0``: x y z intensity f32, ring16 u16, timestamp18 f64; point_step 26.
  Hesai-derived tools write intensity as u8: intensity12 u8, ring13 u16, timestamp15 f64; point_step 23.

Writing goes the other way: :func:`fields_from_dtype` and :func:`make_cloud_message` build the message dict
that ``mcap_ros2.writer.Writer.write_message`` takes from a structured array (data as ``bytes``, fields as a
``list`` of dicts, as that writer requires).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from pipeline.io.ros2_schemas import header_msg, msg_field

__all__ = [
    "INT8",
    "UINT8",
    "INT16",
    "UINT16",
    "INT32",
    "UINT32",
    "FLOAT32",
    "FLOAT64",
    "VELODYNE_XYZIRT",
    "OUSTER_POINT",
    "LAYOUTS",
    "dtype_from_fields",
    "cloud_to_array",
    "xyz_float32",
    "finite_xyz_float32",
    "finite_mask",
    "fields_from_dtype",
    "make_cloud_message",
]

INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)

# PointField datatype -> numpy type code without byte order.
_DATATYPE_CODES: dict[int, str] = {
    INT8: "i1",
    UINT8: "u1",
    INT16: "i2",
    UINT16: "u2",
    INT32: "i4",
    UINT32: "u4",
    FLOAT32: "f4",
    FLOAT64: "f8",
}
_CODE_DATATYPES: dict[str, int] = {code: datatype for datatype, code in _DATATYPE_CODES.items()}

VELODYNE_XYZIRT = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "ring", "time"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
        "offsets": [0, 4, 8, 12, 16, 18],
        "itemsize": 22,
    }
)
"""velodyne_pointcloud ``PointcloudXYZIRT``: ``time`` is seconds relative to the scan; packed, 22 bytes."""

OUSTER_POINT = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u2", "<u4"],
        "offsets": [0, 4, 8, 16, 20, 24, 26, 28, 32],
        "itemsize": 48,
    }
)
"""ouster-ros ``ouster_ros::Point`` ("original"): ``t`` is ns from the scan start, ``range`` mm; 48 bytes."""

LAYOUTS: dict[str, np.dtype] = {"velodyne": VELODYNE_XYZIRT, "ouster": OUSTER_POINT}


def dtype_from_fields(fields: Iterable[Any], point_step: int, is_bigendian: bool = False) -> np.dtype:
    """Structured dtype (``itemsize = point_step``) of a PointCloud2 ``fields`` list.

    ``fields`` holds decoded PointField objects or dicts with ``name``, ``offset``, ``datatype``, ``count``.
    Raises ``ValueError`` naming the field for an unknown datatype, a field past ``point_step`` or a
    repeated name."""
    point_step = int(point_step)
    order = ">" if is_bigendian else "<"
    names: list[str] = []
    formats: list[Any] = []
    offsets: list[int] = []
    for field in fields:
        name = str(msg_field(field, "name"))
        datatype = int(msg_field(field, "datatype"))
        offset = int(msg_field(field, "offset"))
        count = max(int(msg_field(field, "count")), 1)
        code = _DATATYPE_CODES.get(datatype)
        if code is None:
            raise ValueError(
                f"PointField {name!r} has unknown datatype {datatype} (expected 1..8: INT8..FLOAT64)"
            )
        base = np.dtype(order + code)
        size = base.itemsize * count
        if offset < 0 or offset + size > point_step:
            raise ValueError(
                f"PointField {name!r} (offset {offset}, {count} x {base.itemsize} bytes) "
                f"does not fit point_step {point_step}"
            )
        if name in names:
            raise ValueError(f"PointField {name!r} appears twice in the fields list")
        names.append(name)
        formats.append(base if count == 1 else (base, (count,)))
        offsets.append(offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def cloud_to_array(msg: Any) -> np.ndarray:
    """All ``height * width`` points of a PointCloud2 (decoded message or dict) as a flat structured array.

    Zero copy (a read-only view of ``msg.data``) when rows are not padded; one compacting copy otherwise."""
    height, width = int(msg_field(msg, "height")), int(msg_field(msg, "width"))
    point_step, row_step = int(msg_field(msg, "point_step")), int(msg_field(msg, "row_step"))
    dtype = dtype_from_fields(msg_field(msg, "fields"), point_step, bool(msg_field(msg, "is_bigendian")))
    data = msg_field(msg, "data")
    n_points = height * width
    if n_points == 0:
        return np.empty(0, dtype=dtype)
    row_bytes = width * point_step
    if height > 1 and row_step < row_bytes:
        raise ValueError(f"PointCloud2 row_step {row_step} < width * point_step = {row_bytes}")
    needed = (height - 1) * row_step + row_bytes if height > 1 else row_bytes
    if len(data) < needed:
        raise ValueError(
            f"PointCloud2 data has {len(data)} bytes, {height}x{width} points of point_step {point_step} "
            f"and row_step {row_step} need {needed}"
        )
    if height <= 1 or row_step == row_bytes:
        return np.frombuffer(data, dtype=dtype, count=n_points)
    rows = np.ndarray(shape=(height, width), dtype=dtype, buffer=data, strides=(row_step, point_step))
    return np.ascontiguousarray(rows).reshape(n_points)


def _xyz_fields(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    names = points.dtype.names or ()
    missing = [axis for axis in ("x", "y", "z") if axis not in names]
    if missing:
        raise ValueError(f"point array has no field(s) {missing}; its fields are {list(names)}")
    columns = tuple(points[axis] for axis in ("x", "y", "z"))
    for axis, column in zip("xyz", columns):
        if column.ndim != points.ndim:
            raise ValueError(f"field {axis!r} has count > 1; expected one value per point")
    return columns  # type: ignore[return-value]


def _native_triplets(points: np.ndarray) -> np.ndarray | None:
    """The x, y, z of each point as one opaque 12-byte record (a strided view, no copy) when they are adjacent native
    float32 (every driver layout on a little-endian host), else None."""
    _xyz_fields(points)
    (tx, ox), (ty, oy), (tz, oz) = (points.dtype.fields[axis][:2] for axis in ("x", "y", "z"))
    if not (tx == ty == tz == np.dtype(np.float32) and (oy, oz) == (ox + 4, ox + 8)):
        return None
    triplet = np.dtype({"names": ["xyz"], "formats": ["V12"], "offsets": [ox], "itemsize": points.dtype.itemsize})
    return points.reshape(-1).view(triplet)["xyz"]


def xyz_float32(points: np.ndarray) -> np.ndarray:
    """``(N, 3)`` native float32 coordinates of a structured point array (a fresh, writable array).

    NaNs are kept; :func:`finite_xyz_float32` drops invalid points while copying."""
    triplets = _native_triplets(points)
    if triplets is not None:
        # one strided copy of raw 12-byte records viewed as float32: ~2x faster than three 4-byte column copies when
        # point_step is unaligned, and 5x faster again than a float copy of the same triplets
        return np.ascontiguousarray(triplets).view(np.float32).reshape(-1, 3)
    x, y, z = _xyz_fields(points)
    out = np.empty((x.size, 3), dtype=np.float32)
    out[:, 0] = x.reshape(-1)
    out[:, 1] = y.reshape(-1)
    out[:, 2] = z.reshape(-1)
    return out


def finite_xyz_float32(points: np.ndarray) -> tuple[np.ndarray, int]:
    """``((M, 3) native float32, dropped)``: the coordinates of the points whose x, y and z are all finite, and how many
    were not. The mask is taken on the message's own fields and the kept points are gathered from it in one copy
    (no intermediate (N, 3) array; measured no faster than copy-then-filter, but one path for every reader)."""
    finite = finite_mask(points)
    dropped = int(finite.size - np.count_nonzero(finite))
    triplets = _native_triplets(points)
    if triplets is None:
        xyz = xyz_float32(points)
        return (xyz[finite] if dropped else xyz), dropped
    kept = triplets[finite] if dropped else np.ascontiguousarray(triplets)
    return kept.view(np.float32).reshape(-1, 3), dropped


def finite_mask(points: np.ndarray) -> np.ndarray:
    """Boolean ``(N,)`` mask of the points whose x, y and z are all finite.

    Takes an ``(N, 3)`` coordinate array or a structured point array with ``x``, ``y``, ``z`` fields."""
    if points.dtype.names is None:
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"expected (N, 3) coordinates or a structured array, got shape {points.shape}")
        return np.isfinite(points).all(axis=1)
    x, y, z = _xyz_fields(points)
    return (np.isfinite(x) & np.isfinite(y) & np.isfinite(z)).reshape(-1)


def _is_bigendian(dtype: np.dtype) -> bool:
    """The byte order of a structured dtype's multi-byte fields (one order for all of them)."""
    orders = set()
    for name in dtype.names:
        base = dtype.fields[name][0].base
        if base.itemsize > 1:
            orders.add(base.byteorder == ">" or (base.byteorder == "=" and not np.little_endian))
    if len(orders) > 1:
        raise ValueError("PointCloud2 needs one byte order for all fields; the dtype mixes them")
    return orders.pop() if orders else False


def fields_from_dtype(dtype: np.dtype) -> list[dict[str, Any]]:
    """PointCloud2 ``fields`` list (dicts with ``name``, ``offset``, ``datatype``, ``count``) of a
    structured dtype, in the dtype's field order. Raises ``ValueError`` naming a field of a type
    PointCloud2 cannot hold (int64, float16, bool, nested records, multi-dimensional subarrays)."""
    dtype = np.dtype(dtype)
    if dtype.names is None:
        raise ValueError(f"expected a structured dtype, got {dtype}")
    fields = []
    for name in dtype.names:
        field_dtype, offset = dtype.fields[name][:2]
        base, shape = field_dtype.base, field_dtype.shape
        code = f"{base.kind}{base.itemsize}"
        datatype = _CODE_DATATYPES.get(code)
        if datatype is None or len(shape) > 1:
            raise ValueError(
                f"field {name!r} has type {field_dtype}, which PointCloud2 cannot hold "
                f"(supported: int8/16/32, uint8/16/32, float32/64, as scalars or 1-D subarrays)"
            )
        count = int(shape[0]) if shape else 1
        fields.append({"name": name, "offset": int(offset), "datatype": datatype, "count": count})
    return fields


def make_cloud_message(
    points_structured: np.ndarray,
    stamp_ns: int,
    frame_id: str,
    height: int = 1,
    width: int | None = None,
    is_dense: bool = True,
) -> dict[str, Any]:
    """``sensor_msgs/PointCloud2`` message dict of a structured point array, for ``Writer.write_message``.

    ``point_step`` is the dtype's itemsize (padding kept, so the layout is exactly the dtype's),
    ``row_step = width * point_step`` (no row padding), ``is_bigendian`` from the dtype's byte order.
    A ``(height, width)`` array gives its own shape; a flat one of ``N`` points uses ``height`` and
    ``width = N // height``. ``is_dense`` is written as given: pass False if some points are NaN."""
    points = np.asarray(points_structured)
    if points.dtype.names is None:
        raise ValueError(f"expected a structured point array, got dtype {points.dtype}")
    if points.ndim == 2:
        if (height != 1 and height != points.shape[0]) or (width is not None and width != points.shape[1]):
            raise ValueError(f"height/width {height}/{width} disagree with the array shape {points.shape}")
        height, width = points.shape
    elif points.ndim == 1:
        if height < 1:
            raise ValueError(f"height must be >= 1, got {height}")
        if width is None:
            width = points.size // height
        if height * width != points.size:
            raise ValueError(f"height {height} x width {width} != {points.size} points")
    else:
        raise ValueError(f"expected a 1-D or 2-D point array, got shape {points.shape}")
    point_step = points.dtype.itemsize
    return {
        "header": header_msg(stamp_ns, frame_id),
        "height": int(height),
        "width": int(width),
        "fields": fields_from_dtype(points.dtype),
        "is_bigendian": _is_bigendian(points.dtype),
        "point_step": int(point_step),
        "row_step": int(width * point_step),
        "data": np.ascontiguousarray(points).tobytes(),
        "is_dense": bool(is_dense),
    }
