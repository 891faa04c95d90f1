"""MCAP drives of the three profiles written with each profile's own writer, for the reader's tests."""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from mcap.reader import FOOTER_SIZE
from mcap.records import Footer
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from mcap_ros2.writer import Writer as Ros2Writer

from pipeline.io.pointcloud2 import LAYOUTS
from pipeline.io.ros2_schemas import SCHEMAS

T0 = 1_717_171_717_123_456_789  # a 2024 epoch time in ns, not a whole second


LATENCY = 7_654_321  # log_time - stamp, ns


K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])


D = np.array([-0.3691481, 0.1968681, 0.00135370, 0.00056720, -0.0681100])


H, W = 48, 64


LIVOX = np.dtype(  # livox_ros_driver2 xfer_format 0: packed, f64 timestamp at the unaligned offset 18
    {
        "names": ["x", "y", "z", "intensity", "tag", "line", "timestamp"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "u1", "u1", "<f8"],
        "offsets": [0, 4, 8, 12, 16, 17, 18],
        "itemsize": 26,
    }
)


HESAI_U8 = np.dtype(  # Hesai-derived tools: u8 intensity, point_step 23
    {
        "names": ["x", "y", "z", "intensity", "ring", "timestamp"],
        "formats": ["<f4", "<f4", "<f4", "u1", "<u2", "<f8"],
        "offsets": [0, 4, 8, 12, 13, 15],
        "itemsize": 23,
    }
)


CLOUD_TOPICS = {  # topic -> (layout, height)
    "/velodyne_points": (LAYOUTS["velodyne"], 1),
    "/ouster/points": (LAYOUTS["ouster"], 16),
    "/livox/lidar": (LIVOX, 1),
    "/hesai/points": (HESAI_U8, 1),
}


def finite_xyz(points: np.ndarray) -> np.ndarray:
    flat = points.reshape(-1)
    return np.stack([flat["x"], flat["y"], flat["z"]], axis=1).astype(np.float32)


def random_image(rng: np.random.Generator) -> np.ndarray:
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 255 // W, yy * 255 // H, (xx + yy) * 127 // (H + W)], axis=-1)
    return (img + rng.integers(0, 3, img.shape)).clip(0, 255).astype(np.uint8)


def write_ros2(path, messages) -> None:
    """A ROS 2 MCAP of ``(topic, type name, message dict, log time)`` tuples, with the schema texts of ros2_schemas."""
    with open(path, "wb") as f, Ros2Writer(f) as writer:
        schemas = {}
        for topic, type_name, message, log_time in messages:
            if type_name not in schemas:
                schemas[type_name] = writer.register_msgdef(type_name, SCHEMAS[type_name])
            writer.write_message(topic, schemas[type_name], message, log_time=log_time, publish_time=log_time)


def read_footer(f) -> Footer:
    f.seek(-(FOOTER_SIZE + MAGIC_SIZE), 2)
    return next(StreamReader(f, skip_magic=True).records)


def cut_copy(path, out_dir, fraction: float | None = None, size: int | None = None):
    """A copy of the file cut at ``fraction`` of its size or at ``size`` bytes."""
    data = path.read_bytes()
    out = out_dir / f"cut_{path.name}"
    out.write_bytes(data[: size if size is not None else int(len(data) * fraction)])
    return out


# PackedElementField.NumericType (foxglove numbering) -> numpy type of the same values.
FOXGLOVE_TYPES = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}


def foxglove_cloud(xyz: np.ndarray, numeric_type: int, stamp_ns: int, extra_u8: bool = True) -> PointCloud:
    """x, y, z of one numeric type, then (optionally) a UINT8 intensity, packed."""
    code = FOXGLOVE_TYPES[numeric_type]
    names, formats = ["x", "y", "z"], [code] * 3
    if extra_u8:
        names, formats = [*names, "intensity"], [*formats, "u1"]
    packed = np.zeros(len(xyz), np.dtype({"names": names, "formats": formats}))
    packed["x"], packed["y"], packed["z"] = xyz.T
    msg = PointCloud(frame_id="lidar", point_stride=packed.dtype.itemsize, data=packed.tobytes())
    msg.timestamp.FromNanoseconds(stamp_ns)
    for name in names:
        kind = numeric_type if name != "intensity" else PackedElementField.UINT8
        msg.fields.append(PackedElementField(name=name, offset=packed.dtype.fields[name][1], type=kind))
    return msg
