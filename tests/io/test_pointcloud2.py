"""PointCloud2 <-> numpy: hand-built buffers of real driver layouts, byte order, row padding, errors."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from pipeline.io.pointcloud2 import (
    FLOAT32,
    FLOAT64,
    INT16,
    LAYOUTS,
    OUSTER_POINT,
    UINT8,
    UINT16,
    UINT32,
    VELODYNE_XYZIRT,
    cloud_to_array,
    dtype_from_fields,
    fields_from_dtype,
    finite_mask,
    finite_xyz_float32,
    make_cloud_message,
    xyz_float32,
)


def _field(name: str, offset: int, datatype: int, count: int = 1) -> dict:
    return {"name": name, "offset": offset, "datatype": datatype, "count": count}


# livox_ros_driver2 LivoxPointXyzrtlt, #pragma pack(1): f64 timestamp unaligned at 18.
LIVOX_FIELDS = [
    _field("x", 0, FLOAT32),
    _field("y", 4, FLOAT32),
    _field("z", 8, FLOAT32),
    _field("intensity", 12, FLOAT32),
    _field("tag", 16, UINT8),
    _field("line", 17, UINT8),
    _field("timestamp", 18, FLOAT64),
]
LIVOX_STRUCT = "ffffBBd"  # 26 bytes with no alignment

# Hesai-derived (PCAP-to-bag tools): intensity as u8, ring u16 at 13, f64 at 15; 23 bytes.
HESAI_U8_FIELDS = [
    _field("x", 0, FLOAT32),
    _field("y", 4, FLOAT32),
    _field("z", 8, FLOAT32),
    _field("intensity", 12, UINT8),
    _field("ring", 13, UINT16),
    _field("timestamp", 15, FLOAT64),
]
HESAI_U8_STRUCT = "fffBHd"

LIVOX_POINTS = [
    (1.5, -2.25, 0.125, 37.0, 16, 3, 1.7e18 + 12345.0),
    (-0.5, 8.0, -1.75, 250.0, 0, 5, 1.7e18 + 99999.0),
    (100.25, 0.0, 3.5, 0.0, 255, 0, 1.7e18),
]
HESAI_POINTS = [
    (1.5, -2.25, 0.125, 200, 0, 1718000000.123456),
    (-0.5, 8.0, -1.75, 7, 31, 1718000000.223456),
    (3.0, 4.0, 5.0, 255, 65535, 1718000000.5),
]
LIVOX_NAMES = ["x", "y", "z", "intensity", "tag", "line", "timestamp"]
HESAI_NAMES = ["x", "y", "z", "intensity", "ring", "timestamp"]


def _pack(fmt: str, rows: list[tuple], order: str = "<") -> bytes:
    return b"".join(struct.pack(order + fmt, *row) for row in rows)


def _cloud(fields, point_step, data, width, height=1, row_step=None, is_bigendian=False) -> dict:
    return {
        "height": height,
        "width": width,
        "fields": fields,
        "is_bigendian": is_bigendian,
        "point_step": point_step,
        "row_step": width * point_step if row_step is None else row_step,
        "data": data,
        "is_dense": True,
    }


def _assert_rows(arr: np.ndarray, names: list[str], rows: list[tuple]) -> None:
    assert len(arr) == len(rows)
    for i, row in enumerate(rows):
        for name, value in zip(names, row):
            # f32 inputs are exactly representable in f32; f64 and ints compare exactly.
            assert arr[name][i] == value, (i, name, arr[name][i], value)


@pytest.mark.parametrize(
    "fields, fmt, point_step, rows, names",
    [
        (LIVOX_FIELDS, LIVOX_STRUCT, 26, LIVOX_POINTS, LIVOX_NAMES),
        (HESAI_U8_FIELDS, HESAI_U8_STRUCT, 23, HESAI_POINTS, HESAI_NAMES),
    ],
    ids=["livox26", "hesai23"],
)
def test_unaligned_layouts_parse_struct_packed_bytes(fields, fmt, point_step, rows, names):
    assert struct.calcsize("<" + fmt) == point_step
    dtype = dtype_from_fields(fields, point_step, is_bigendian=False)
    assert dtype.itemsize == point_step
    assert [dtype.fields[f["name"]][1] for f in fields] == [f["offset"] for f in fields]
    data = _pack(fmt, rows)
    arr = cloud_to_array(_cloud(fields, point_step, data, width=len(rows)))
    _assert_rows(arr, names, rows)
    assert not arr.flags.owndata and np.shares_memory(arr, np.frombuffer(data, np.uint8))  # zero copy


def test_big_endian_flag_selects_byte_order():
    data = _pack(LIVOX_STRUCT, LIVOX_POINTS, order=">")
    arr = cloud_to_array(_cloud(LIVOX_FIELDS, 26, data, width=3, is_bigendian=True))
    _assert_rows(arr, LIVOX_NAMES, LIVOX_POINTS)
    # The same bytes read as little-endian give other values: the flag matters.
    wrong = cloud_to_array(_cloud(LIVOX_FIELDS, 26, data, width=3, is_bigendian=False))
    assert wrong["x"][0] != LIVOX_POINTS[0][0]
    # xyz_float32 converts to native float32 whatever the message's byte order.
    xyz = xyz_float32(arr)
    assert xyz.dtype == np.dtype(np.float32) and xyz.dtype.isnative
    np.testing.assert_array_equal(xyz, np.array([p[:3] for p in LIVOX_POINTS], np.float32))


@pytest.mark.parametrize("order", ["<", ">"], ids=["native", "big-endian"])
def test_finite_xyz_drops_non_finite_points_in_one_copy(order):
    nan, inf = float("nan"), float("inf")
    points = [(1.5, -2.0, 3.25, 10.0, 7, 1, 0.5), (nan, 0.0, 1.0, 11.0, 0, 2, 0.6), (4.0, inf, 1.0, 12.0, 0, 3, 0.7),
              (0.5, 0.25, -1.0, 13.0, 9, 4, 0.8), (1.0, 2.0, -inf, 14.0, 0, 5, 0.9)]
    data = _pack(LIVOX_STRUCT, points, order=order)
    arr = cloud_to_array(_cloud(LIVOX_FIELDS, 26, data, width=5, is_bigendian=order == ">"))
    xyz, dropped = finite_xyz_float32(arr)
    assert dropped == 3 and xyz.dtype == np.dtype(np.float32) and xyz.dtype.isnative and xyz.flags.c_contiguous
    np.testing.assert_array_equal(xyz, np.array([points[0][:3], points[3][:3]], np.float32))
    xyz[0, 0] = 99.0  # a fresh array, never a view into the message
    assert cloud_to_array(_cloud(LIVOX_FIELDS, 26, data, width=5, is_bigendian=order == ">"))["x"][0] == 1.5
    clean, none_dropped = finite_xyz_float32(arr[[0, 3]])
    assert none_dropped == 0
    np.testing.assert_array_equal(clean, np.array([points[0][:3], points[3][:3]], np.float32))


def test_row_step_padding_is_skipped():
    height, width, point_step, pad = 2, 3, 23, 5
    rows_pts = [HESAI_POINTS, [tuple(v * 2 if isinstance(v, float) else v for v in p) for p in HESAI_POINTS]]
    data = b"".join(_pack(HESAI_U8_STRUCT, r) + b"\xab" * pad for r in rows_pts)
    msg = _cloud(HESAI_U8_FIELDS, point_step, data, width, height=height, row_step=width * point_step + pad)
    arr = cloud_to_array(msg)
    assert arr.shape == (height * width,)
    _assert_rows(arr, HESAI_NAMES, rows_pts[0] + rows_pts[1])


def test_row_step_too_small_or_data_short_raise():
    data = _pack(HESAI_U8_STRUCT, HESAI_POINTS * 2)
    with pytest.raises(ValueError, match="row_step"):
        cloud_to_array(_cloud(HESAI_U8_FIELDS, 23, data, 3, height=2, row_step=60))
    with pytest.raises(ValueError, match="bytes"):
        cloud_to_array(_cloud(HESAI_U8_FIELDS, 23, data[:-1], 3, height=2))


def test_unknown_datatype_names_the_field():
    fields = [_field("x", 0, FLOAT32), _field("weird_field", 4, 9)]
    with pytest.raises(ValueError, match="weird_field"):
        dtype_from_fields(fields, 12, False)


def test_field_past_point_step_and_duplicate_name_raise():
    with pytest.raises(ValueError, match="timestamp"):
        dtype_from_fields(LIVOX_FIELDS, 25, False)
    with pytest.raises(ValueError, match="'x'"):
        dtype_from_fields([_field("x", 0, FLOAT32), _field("x", 4, FLOAT32)], 8, False)


def test_count_gt1_is_subarray_and_count0_is_scalar():
    fields = [_field("x", 0, FLOAT32, count=0), _field("desc", 4, INT16, count=3)]
    dtype = dtype_from_fields(fields, 12, False)
    assert dtype["x"].shape == () and dtype["desc"].shape == (3,)
    data = struct.pack("<fhhh2x", 2.5, -1, 2, -3) + struct.pack("<fhhh2x", 4.0, 7, 8, 9)
    arr = cloud_to_array(_cloud(fields, 12, data, width=2))
    np.testing.assert_array_equal(arr["desc"], [[-1, 2, -3], [7, 8, 9]])
    assert fields_from_dtype(dtype) == [_field("x", 0, FLOAT32), _field("desc", 4, INT16, count=3)]


def test_named_layouts():
    assert LAYOUTS == {"velodyne": VELODYNE_XYZIRT, "ouster": OUSTER_POINT}
    assert VELODYNE_XYZIRT.itemsize == 22 and OUSTER_POINT.itemsize == 48
    assert fields_from_dtype(VELODYNE_XYZIRT) == [
        _field("x", 0, FLOAT32),
        _field("y", 4, FLOAT32),
        _field("z", 8, FLOAT32),
        _field("intensity", 12, FLOAT32),
        _field("ring", 16, UINT16),
        _field("time", 18, FLOAT32),
    ]
    assert fields_from_dtype(OUSTER_POINT) == [
        _field("x", 0, FLOAT32),
        _field("y", 4, FLOAT32),
        _field("z", 8, FLOAT32),
        _field("intensity", 16, FLOAT32),
        _field("t", 20, UINT32),
        _field("reflectivity", 24, UINT16),
        _field("ring", 26, UINT16),
        _field("ambient", 28, UINT16),
        _field("range", 32, UINT32),
    ]
    # dtype_from_fields inverts fields_from_dtype (padding included).
    for dtype in LAYOUTS.values():
        assert dtype_from_fields(fields_from_dtype(dtype), dtype.itemsize, False) == dtype


def test_fields_from_dtype_rejects_unsupported_types():
    with pytest.raises(ValueError, match="stamp64"):
        fields_from_dtype(np.dtype([("x", "<f4"), ("stamp64", "<i8")]))


def test_make_cloud_message_round_trips_in_memory(rng):
    pts = np.zeros((4, 5), OUSTER_POINT)
    for name in OUSTER_POINT.names:
        pts[name] = rng.integers(0, 1000, size=pts.shape)
    msg = make_cloud_message(pts, 1_700_000_000_123_456_789, "os_sensor")
    assert (msg["height"], msg["width"], msg["point_step"], msg["row_step"]) == (4, 5, 48, 240)
    assert msg["header"] == {"stamp": {"sec": 1_700_000_000, "nanosec": 123_456_789}, "frame_id": "os_sensor"}
    assert isinstance(msg["data"], bytes) and len(msg["data"]) == 20 * 48
    back = cloud_to_array(msg)
    assert back.dtype == OUSTER_POINT
    np.testing.assert_array_equal(back, pts.reshape(-1))
    with pytest.raises(ValueError, match="height"):
        make_cloud_message(pts.reshape(-1), 0, "os_sensor", height=3)

    big = pts.reshape(-1).astype(OUSTER_POINT.newbyteorder(">"))
    msg_be = make_cloud_message(big, 0, "os_sensor")
    assert msg_be["is_bigendian"] is True
    np.testing.assert_array_equal(cloud_to_array(msg_be)["range"], pts["range"].reshape(-1))


def test_xyz_float32_and_finite_mask():
    pts = np.zeros(4, VELODYNE_XYZIRT)
    pts["x"] = [1.0, np.nan, 3.0, 4.0]
    pts["y"] = [0.5, 1.0, np.inf, 2.0]
    pts["z"] = [-1.0, 0.0, 0.0, 7.0]
    xyz = xyz_float32(pts)
    assert xyz.shape == (4, 3) and xyz.dtype == np.float32 and xyz.flags.writeable
    np.testing.assert_array_equal(xyz[[0, 3]], [[1.0, 0.5, -1.0], [4.0, 2.0, 7.0]])
    np.testing.assert_array_equal(finite_mask(pts), [True, False, False, True])
    np.testing.assert_array_equal(finite_mask(xyz), [True, False, False, True])
    with pytest.raises(ValueError, match="z"):
        xyz_float32(np.zeros(2, [("x", "<f4"), ("y", "<f4")]))
    # Non-adjacent or mixed-type coordinates take the per-column path and give the same values.
    odd = np.zeros(
        4, {"names": ["z", "x", "y"], "formats": ["<f4", ">f8", "<f4"], "offsets": [0, 4, 13], "itemsize": 17}
    )
    for axis in "xyz":
        odd[axis] = pts[axis]
    np.testing.assert_array_equal(xyz_float32(odd), xyz)
    np.testing.assert_array_equal(xyz_float32(pts.reshape(2, 2)), xyz)


def test_empty_cloud():
    msg = make_cloud_message(np.zeros(0, VELODYNE_XYZIRT), 0, "velodyne")
    arr = cloud_to_array(msg)
    assert arr.shape == (0,) and xyz_float32(arr).shape == (0, 3)
