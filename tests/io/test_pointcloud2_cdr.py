"""The fast PointCloud2 decoder gives what mcap_ros2's generic decoder gives, for every driver layout."""


import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.io.mcap_writer import DriveWriter
from pipeline.io.pointcloud2 import LAYOUTS, cloud_to_array
from pipeline.io.pointcloud2_cdr import PointCloud2Factory, decode_pointcloud2
from tests.io.test_mcap_writer import random_points


def _payloads(tmp_path, layout: str, height: int):
    rng = np.random.default_rng(1)
    points = random_points(rng, LAYOUTS[layout], 64 * height)
    path = tmp_path / f"{layout}.mcap"
    with DriveWriter(path) as w:
        w.write_cloud("/points", 1_700_000_000_123_456_789, 1_700_000_000_200_000_000, "lidar_frame",
                      points.reshape(height, -1) if height > 1 else points, height=height)
    with open(path, "rb") as f:
        (schema, _, message), = make_reader(f).iter_messages()
    return schema, message.data, points


@pytest.mark.parametrize("layout, height", [(name, 1) for name in LAYOUTS] + [("ouster", 4)])
def test_same_message_as_the_generic_decoder(tmp_path, layout, height):
    schema, payload, points = _payloads(tmp_path, layout, height)
    generic = DecoderFactory().decoder_for("cdr", schema)(payload)
    fast = PointCloud2Factory(DecoderFactory()).decoder_for("cdr", schema)(payload)
    assert (fast.header.stamp.sec, fast.header.stamp.nanosec, fast.header.frame_id) == \
        (generic.header.stamp.sec, generic.header.stamp.nanosec, generic.header.frame_id) == \
        (1_700_000_000, 123_456_789, "lidar_frame")
    for name in ("height", "width", "is_bigendian", "point_step", "row_step", "is_dense"):
        assert getattr(fast, name) == getattr(generic, name), name
    assert [(f.name, f.offset, f.datatype, f.count) for f in fast.fields] == \
        [(f.name, f.offset, f.datatype, f.count) for f in generic.fields]
    assert bytes(fast.data) == generic.data and isinstance(fast.data, memoryview) and fast.data.readonly
    np.testing.assert_array_equal(cloud_to_array(fast), points)


def test_other_schemas_fall_through_and_bad_payloads_are_value_errors(tmp_path):
    schema, payload, _ = _payloads(tmp_path, "velodyne", 1)
    other = type(schema)(id=9, name="sensor_msgs/msg/Image", encoding="ros2msg", data=b"")
    assert PointCloud2Factory(DecoderFactory()).decoder_for("cdr", other) is None
    assert PointCloud2Factory(DecoderFactory()).decoder_for("ros1", schema) is None
    with pytest.raises(ValueError, match="ends at byte"):
        decode_pointcloud2(payload[: len(payload) // 2])
    with pytest.raises(ValueError, match="little-endian"):
        decode_pointcloud2(b"\x00\x00\x00\x00" + payload[4:])
