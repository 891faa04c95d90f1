"""DriveReader on real MCAP files of the three profiles (ROS 2, ROS 1, Foxglove protobuf), written here with the
profile's own writer, and on bad input: truncated files, files that are not MCAP, missing topics, unsupported camera
models, empty clouds, NaN/inf points, images that do not decode, schemas that cannot be decoded."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage as FoxgloveCompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import FOOTER_SIZE, make_reader
from mcap.records import Footer
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from mcap.writer import IndexType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.writer import Writer as ProtobufWriter
from mcap_ros1._vendor.genpy.dynamic import generate_dynamic
from mcap_ros1.writer import Writer as Ros1Writer
from mcap_ros2.writer import Writer as Ros2Writer

from pipeline.core.camera import PinholeCamera
from pipeline.io.mcap_reader import DriveError, DriveReader, Stamp
from pipeline.io.mcap_writer import DriveWriter
from pipeline.core.geometry import matrix_to_quaternion_xyzw
from pipeline.io.pointcloud2 import LAYOUTS, fields_from_dtype
from pipeline.io.ros2_schemas import SCHEMAS, header_msg
from tests.test_drive_writer import _random_points, _random_rigid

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


def _xyz(points: np.ndarray) -> np.ndarray:
    flat = points.reshape(-1)
    return np.stack([flat["x"], flat["y"], flat["z"]], axis=1).astype(np.float32)


def _image(rng: np.random.Generator) -> np.ndarray:
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 255 // W, yy * 255 // H, (xx + yy) * 127 // (H + W)], axis=-1)
    return (img + rng.integers(0, 3, img.shape)).clip(0, 255).astype(np.uint8)


def _write_ros2(path, messages) -> None:
    """A ROS 2 MCAP of ``(topic, type name, message dict, log time)`` tuples, with the schema texts of ros2_schemas."""
    with open(path, "wb") as f, Ros2Writer(f) as writer:
        schemas = {}
        for topic, type_name, message, log_time in messages:
            if type_name not in schemas:
                schemas[type_name] = writer.register_msgdef(type_name, SCHEMAS[type_name])
            writer.write_message(topic, schemas[type_name], message, log_time=log_time, publish_time=log_time)


def _footer(f) -> Footer:
    f.seek(-(FOOTER_SIZE + MAGIC_SIZE), 2)
    return next(StreamReader(f, skip_magic=True).records)


def _cut(path, out_dir, fraction: float | None = None, size: int | None = None):
    """A copy of the file cut at ``fraction`` of its size or at ``size`` bytes."""
    data = path.read_bytes()
    out = out_dir / f"cut_{path.name}"
    out.write_bytes(data[: size if size is not None else int(len(data) * fraction)])
    return out


# ---------------------------------------------------------------------------------------------------- ROS 2


@pytest.fixture(scope="module")
def ros2(tmp_path_factory):
    """A ROS 2 drive: TF, 3 camera frames (info + jpeg + png + bgr8 + rgb8 + mono8), 3 clouds in each of 4 driver
    layouts (the second Velodyne one with NaN and inf), one empty cloud."""
    rng = np.random.default_rng(7)
    truth = {
        "T": {"velodyne": _random_rigid(rng), "camera_optical": _random_rigid(rng)},
        "images": [_image(rng) for _ in range(3)],
        "cam_stamps": [T0 + i * 33_333_333 for i in range(3)],
        "cloud_stamps": [T0 + 5 + i * 100_000_000 for i in range(3)],
        "clouds": {topic: [_random_points(rng, dtype, 512) for _ in range(3)] for topic, (dtype, _) in CLOUD_TOPICS.items()},
    }
    velo = truth["clouds"]["/velodyne_points"][1]
    velo["x"][::7] = np.nan
    velo["z"][3::11] = np.inf
    velo["y"][5::13] = -np.inf
    path = tmp_path_factory.mktemp("ros2") / "drive.mcap"
    with DriveWriter(path, chunk_size=32 * 1024) as w:
        w.write_tf_static([("base_link", c, T) for c, T in truth["T"].items()], stamp_ns=T0 - 1, log_time_ns=T0)
        for i, (img, s) in enumerate(zip(truth["images"], truth["cam_stamps"])):
            w.write_camera_info("/camera/camera_info", s, s + LATENCY, "camera_optical", W, H, K, D)
            w.write_compressed_image("/camera/image_raw/compressed", s, s + LATENCY, "camera_optical", img)
            w.write_compressed_image("/camera/png/compressed", s, s + LATENCY, "camera_optical", img, format="png")
            w.write_image("/camera/image_raw", s, s + LATENCY, "camera_optical", img)
            w.write_image("/camera/rgb", s, s + LATENCY, "camera_optical", img[..., ::-1], encoding="rgb8")
            w.write_image("/camera/mono", s, s + LATENCY, "camera_optical", img[..., 1], encoding="mono8")
        for i, s in enumerate(truth["cloud_stamps"]):
            for topic, (_, height) in CLOUD_TOPICS.items():
                w.write_cloud(topic, s, s + LATENCY, "lidar", truth["clouds"][topic][i], height=height)
        w.write_cloud("/empty/points", T0, T0 + LATENCY, "lidar", np.zeros(0, LAYOUTS["velodyne"]))
    return path, truth


def test_ros2_inventory(ros2):
    path, _ = ros2
    with DriveReader(path) as reader:
        inv = reader.inventory
        assert reader.warnings == []
    assert (inv.path, inv.size_bytes, inv.profile, inv.truncated) == (str(path), path.stat().st_size, "ros2", None)
    assert (inv.start_ns, inv.end_ns) == (T0, T0 + 5 + 200_000_000 + LATENCY)
    assert inv.duration_s == pytest.approx((inv.end_ns - inv.start_ns) / 1e9)
    by_topic = {t.topic: (t.schema, t.message_encoding, t.count, t.kind) for t in inv.topics}
    assert by_topic["/tf_static"] == ("tf2_msgs/msg/TFMessage", "cdr", 1, "transforms")
    assert by_topic["/camera/camera_info"] == ("sensor_msgs/msg/CameraInfo", "cdr", 3, "camera_info")
    assert by_topic["/camera/image_raw/compressed"] == ("sensor_msgs/msg/CompressedImage", "cdr", 3, "image")
    assert by_topic["/camera/mono"] == ("sensor_msgs/msg/Image", "cdr", 3, "image")
    assert by_topic["/ouster/points"] == ("sensor_msgs/msg/PointCloud2", "cdr", 3, "cloud")
    assert by_topic["/empty/points"][2:] == (1, "cloud")
    assert len(by_topic) == 12


def test_ros2_stamps_exact(ros2):
    path, truth = ros2
    with DriveReader(path) as reader:
        cam = reader.stamps("/camera/image_raw/compressed")
        lidar = reader.stamps("/ouster/points")
        info = reader.stamps("/camera/camera_info")
    assert cam == [Stamp(i, s + LATENCY, s, "camera_optical") for i, s in enumerate(truth["cam_stamps"])]
    assert lidar == [Stamp(i, s + LATENCY, s, "lidar") for i, s in enumerate(truth["cloud_stamps"])]
    assert [s.stamp_ns for s in info] == truth["cam_stamps"]


@pytest.mark.parametrize("topic", sorted(CLOUD_TOPICS))
def test_ros2_cloud_layouts_bit_exact(ros2, topic):
    path, truth = ros2
    with DriveReader(path) as reader:
        clouds = list(reader.clouds(topic, range(3)))
    assert [c.stamp for c in clouds] == [
        Stamp(i, s + LATENCY, s, "lidar") for i, s in enumerate(truth["cloud_stamps"])
    ]
    for i, cloud in enumerate(clouds):
        expected = _xyz(truth["clouds"][topic][i])
        finite = np.isfinite(expected).all(axis=1)
        assert cloud.xyz.dtype == np.float32 and cloud.xyz.shape == (finite.sum(), 3)
        assert cloud.xyz.tobytes() == expected[finite].tobytes()
        assert cloud.dropped_points == (~finite).sum()


def test_nan_and_inf_points_dropped_and_counted(ros2):
    path, truth = ros2
    with DriveReader(path) as reader:
        (cloud,) = reader.clouds("/velodyne_points", [1])
    points = truth["clouds"]["/velodyne_points"][1]
    bad = ~(np.isfinite(points["x"]) & np.isfinite(points["y"]) & np.isfinite(points["z"]))
    assert bad.sum() > 100 and cloud.dropped_points == bad.sum()
    assert np.isfinite(cloud.xyz).all() and len(cloud.xyz) == 512 - bad.sum()


def test_empty_cloud(ros2):
    path, _ = ros2
    with DriveReader(path) as reader:
        (cloud,) = reader.clouds("/empty/points", [0])
    assert cloud.xyz.shape == (0, 3) and cloud.xyz.dtype == np.float32 and cloud.dropped_points == 0


def test_clouds_only_requested_indices_in_order(ros2):
    path, truth = ros2
    with DriveReader(path) as reader:
        cold = [c.stamp.index for c in reader.clouds("/livox/lidar", [2, 0, 2])]  # no stamps yet: full scan
        reader.stamps("/livox/lidar")
        warm = list(reader.clouds("/livox/lidar", [2, 1]))  # after stamps: only the log-time span is read
        with pytest.raises(IndexError, match="has 3 messages; no index 3"):
            reader.clouds("/livox/lidar", [0, 3])
        assert list(reader.clouds("/livox/lidar", [])) == []
    assert cold == [0, 2]
    assert [c.stamp.index for c in warm] == [1, 2]
    assert warm[1].xyz.tobytes() == _xyz(truth["clouds"]["/livox/lidar"][2]).tobytes()


def test_ros2_images(ros2):
    path, truth = ros2
    with DriveReader(path) as reader:
        read = {
            topic: list(reader.images(topic, range(3)))
            for topic in ("/camera/image_raw/compressed", "/camera/png/compressed", "/camera/image_raw",
                          "/camera/rgb", "/camera/mono")
        }
        assert reader.warnings == []
    for i, img in enumerate(truth["images"]):
        for topic in ("/camera/png/compressed", "/camera/image_raw", "/camera/rgb"):
            frame = read[topic][i]
            assert frame.bgr.dtype == np.uint8 and frame.bgr.flags.c_contiguous
            np.testing.assert_array_equal(frame.bgr, img)
        np.testing.assert_array_equal(read["/camera/mono"][i].bgr, np.repeat(img[..., 1:2], 3, axis=2))
        jpeg = read["/camera/image_raw/compressed"][i]
        assert jpeg.bgr.shape == (H, W, 3) and np.abs(jpeg.bgr.astype(int) - img).mean() < 4
        assert jpeg.stamp == Stamp(i, truth["cam_stamps"][i] + LATENCY, truth["cam_stamps"][i], "camera_optical")


def test_ros2_camera_info_exact(ros2):
    path, _ = ros2
    with DriveReader(path) as reader:
        intrinsics = reader.camera_info(reader.topic_for("camera_info"))
    assert (intrinsics.topic, intrinsics.frame_id, intrinsics.model) == ("/camera/camera_info", "camera_optical",
                                                                         "plumb_bob")
    assert (intrinsics.width, intrinsics.height) == (W, H)
    assert intrinsics.K.dtype == np.float64 and intrinsics.K.tolist() == K.tolist()
    assert intrinsics.D.shape == (5,) and intrinsics.D.tolist() == D.tolist()
    assert intrinsics.camera() == PinholeCamera(K, D, W, H)


def test_ros2_static_transforms_exact(ros2):
    path, truth = ros2
    with DriveReader(path) as reader:
        default = reader.static_transforms()
        explicit = reader.static_transforms("/tf_static")
        with pytest.raises(DriveError, match=r"topic /velodyne_points holds sensor_msgs/msg/PointCloud2, not "
                                             r"TFMessage/FrameTransform"):
            reader.static_transforms("/velodyne_points")
    for got in (default, explicit):
        assert [(p, c) for p, c, _ in got] == [("base_link", "velodyne"), ("base_link", "camera_optical")]
        for _, child, T in got:
            np.testing.assert_allclose(T, truth["T"][child], rtol=0, atol=1e-12)


def test_topic_for(ros2):
    path, _ = ros2
    p = str(path)
    with DriveReader(path) as reader:
        assert reader.topic_for("transforms") == "/tf_static"
        assert reader.topic_for("image", "/camera/rgb") == "/camera/rgb"
        with pytest.raises(DriveError) as missing:
            reader.topic_for("cloud", "/lidar")
        with pytest.raises(DriveError) as wrong_kind:
            reader.topic_for("cloud", "/camera/rgb")
        with pytest.raises(DriveError) as several_images:
            reader.topic_for("image")
        with pytest.raises(DriveError, match="choose one with --lidar-topic"):
            reader.topic_for("cloud")
        with pytest.raises(DriveError, match="no topic '/nope'"):
            reader.stamps("/nope")
        with pytest.raises(ValueError, match="kind must be one of"):
            reader.topic_for("lidar")
    message = str(missing.value)
    assert message.startswith(f"{p}: no topic '/lidar' (expected a PointCloud2/PointCloud topic); topics: ")
    assert "/ouster/points (sensor_msgs/msg/PointCloud2, 3 messages)" in message
    assert "/tf_static (tf2_msgs/msg/TFMessage, 1 message)" in message
    assert str(wrong_kind.value).startswith(f"{p}: topic /camera/rgb holds sensor_msgs/msg/Image, not PointCloud2")
    assert str(several_images.value).startswith(f"{p}: 5 Image/CompressedImage/RawImage topics (/camera/image_raw, ")
    assert str(several_images.value).endswith("choose one with --image-topic")


def test_no_topic_of_a_kind(tmp_path):
    path = tmp_path / "camera_only.mcap"
    with DriveWriter(path) as w:
        w.write_image("/cam", T0, T0, "cam", np.zeros((4, 4, 3), np.uint8))
    with DriveReader(path) as reader:
        with pytest.raises(DriveError) as none:
            reader.topic_for("cloud")
        assert reader.static_transforms() == []
        assert reader.topic_for("image") == "/cam"
    assert str(none.value) == (
        f"{path}: no PointCloud2/PointCloud topic with messages; topics: /cam (sensor_msgs/msg/Image, 1 message)"
    )


# ---------------------------------------------------------------------------------------------------- bad input


def test_truncated_file_reads_what_is_there(ros2, tmp_path):
    path, truth = ros2
    cut = _cut(path, tmp_path, fraction=0.6)
    with DriveReader(path) as full, DriveReader(cut) as reader:
        inv = reader.inventory
        assert inv.truncated is not None and inv.truncated.startswith("cut inside a chunk record at byte ")
        assert f" of {cut.stat().st_size} (" in inv.truncated and "messages of the" in inv.truncated
        assert reader.warnings == [f"{cut}: truncated: {inv.truncated}"]
        topics = {t.topic: t.count for t in inv.topics}
        full_topics = {t.topic: t.count for t in full.inventory.topics}
        assert 0 < sum(topics.values()) < sum(full_topics.values())
        assert all(topics[t] <= full_topics[t] for t in topics)
        for topic in ("/velodyne_points", "/camera/png/compressed"):
            stamps = reader.stamps(topic)
            assert len(stamps) == topics[topic] and stamps == full.stamps(topic)[: len(stamps)]
        n = topics["/ouster/points"]
        assert n >= 1
        for cloud, i in zip(reader.clouds("/ouster/points", range(n)), range(n)):
            assert cloud.xyz.tobytes() == _xyz(truth["clouds"]["/ouster/points"][i]).tobytes()
        assert len(reader.static_transforms()) == 2
        assert inv.end_ns < full.inventory.end_ns


def test_truncated_in_summary_section_reads_every_message(ros2, tmp_path):
    path, _ = ros2
    cut = _cut(path, tmp_path, size=path.stat().st_size - 40)
    with DriveReader(path) as full, DriveReader(cut) as reader:
        assert "every message was read" in reader.inventory.truncated
        assert reader.inventory.topics == full.inventory.topics
        assert reader.stamps("/hesai/points") == full.stamps("/hesai/points")


def test_truncated_before_any_message(ros2, tmp_path):
    path, _ = ros2
    cut = _cut(path, tmp_path, size=30)
    with DriveReader(cut) as reader:
        assert reader.inventory.topics == () and reader.inventory.start_ns is None
        assert reader.inventory.truncated.startswith("cut inside a header record at byte 8 of 30")
        with pytest.raises(DriveError, match="no PointCloud2/PointCloud topic with messages; topics: none"):
            reader.topic_for("cloud")


def test_damaged_summary_section(ros2, tmp_path):
    path, _ = ros2
    with open(path, "rb") as f:
        summary_start = _footer(f).summary_start
    data = bytearray(path.read_bytes())
    footer_start = len(data) - FOOTER_SIZE - MAGIC_SIZE
    data[summary_start:footer_start] = np.random.default_rng(0).bytes(footer_start - summary_start)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with DriveReader(path) as full, DriveReader(damaged) as reader:
        (warning,) = reader.warnings
        assert warning.startswith(f"{damaged}: damaged: the summary section is unreadable (RecordLengthLimitExceeded")
        assert warning.endswith(f"at byte {summary_start} of {len(data)}; every message was read")
        assert reader.inventory.topics == full.inventory.topics
        assert reader.stamps("/camera/mono") == full.stamps("/camera/mono")


def test_finished_file_without_summary_is_indexed_by_a_scan(ros2, tmp_path):
    path, truth = ros2
    bare = tmp_path / "bare.mcap"  # the Hesai topic copied into a file with no statistics and no indexes
    with open(path, "rb") as src, open(bare, "wb") as dst:
        writer = McapWriter(dst, chunk_size=4096, index_types=IndexType.NONE, use_statistics=False,
                            repeat_channels=False, repeat_schemas=False)
        writer.start("ros2", "test")
        channel_ids = {}
        for schema, channel, message in make_reader(src).iter_messages(topics=["/hesai/points"]):
            if channel.id not in channel_ids:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schema_id)
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    with DriveReader(bare) as reader:
        assert reader.warnings == [] and reader.inventory.truncated is None
        assert [(t.topic, t.count) for t in reader.inventory.topics] == [("/hesai/points", 3)]
        assert [s.stamp_ns for s in reader.stamps("/hesai/points")] == truth["cloud_stamps"]
        (cloud,) = reader.clouds("/hesai/points", [2])
        assert cloud.xyz.tobytes() == _xyz(truth["clouds"]["/hesai/points"][2]).tobytes()


@pytest.mark.parametrize(
    "content, why",
    [
        (b"", "empty file"),
        (b"\x89MC", "only 3 bytes"),
        (np.random.default_rng(0).bytes(4096), "starts with bytes "),
        (b"\x89MCAP0\r\n", None),  # the magic alone: a file cut right after it is an MCAP with nothing in it
    ],
)
def test_not_mcap(tmp_path, content, why):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    if why is None:
        with DriveReader(path) as reader:
            assert reader.inventory.topics == () and reader.inventory.truncated is not None
        return
    with pytest.raises(DriveError) as error:
        DriveReader(path)
    assert str(error.value).startswith(f"{path}: not an MCAP file ({why}")


def test_missing_path_and_directory(tmp_path):
    with pytest.raises(DriveError, match=r"nope\.mcap: no such file$"):
        DriveReader(tmp_path / "nope.mcap")
    with pytest.raises(DriveError, match="is a directory, expected an MCAP file"):
        DriveReader(tmp_path)


@pytest.mark.parametrize(
    "model, coefficients, expected",
    [
        ("plumb_bob", D, D),
        ("", D, D),
        ("", [], np.zeros(5)),
        ("plumb_bob", D[:4], [*D[:4], 0.0]),
        ("rational_polynomial", [*D, 0.01, 0.02, 0.03], "distortion model 'rational_polynomial' with 8 coefficients"),
        ("equidistant", D[:4], "distortion model 'equidistant' with 4 coefficients"),
        ("", D[:4], "distortion model '' with 4 coefficients"),
    ],
)
def test_camera_models(tmp_path, model, coefficients, expected):
    path = tmp_path / "info.mcap"
    info = {"header": header_msg(T0, "cam"), "height": H, "width": W, "distortion_model": model,
            "d": [float(c) for c in coefficients], "k": K.reshape(-1).tolist()}
    _write_ros2(path, [("/info", "sensor_msgs/msg/CameraInfo", info, T0)])
    with DriveReader(path) as reader:
        if isinstance(expected, str):
            with pytest.raises(DriveError) as error:
                reader.camera_info("/info")
            assert str(error.value).startswith(f"{path}: camera info on /info: {expected} is not supported")
        else:
            intrinsics = reader.camera_info("/info")
            assert intrinsics.D.tolist() == list(expected) and intrinsics.model == "plumb_bob"


def test_camera_info_with_zero_k(tmp_path):
    path = tmp_path / "zero_k.mcap"
    with DriveWriter(path) as w:
        w.write_camera_info("/info", T0, T0, "cam", W, H, np.zeros((3, 3)), np.zeros(5))
    with DriveReader(path) as reader, pytest.raises(DriveError, match=r"camera info on /info: K is all zero"):
        reader.camera_info("/info")


def test_images_that_do_not_decode(tmp_path, rng):
    path = tmp_path / "bad_images.mcap"
    img = _image(rng)
    padded = np.zeros((H, W * 3 + 8), np.uint8)  # bgr8 rows padded by 8 bytes
    padded[:, : W * 3] = img.reshape(H, W * 3)
    padded[:, W * 3:] = 255
    raw = {"header": header_msg(T0, "cam"), "height": H, "width": W, "is_bigendian": 0}
    _write_ros2(path, [
        ("/raw", "sensor_msgs/msg/Image", {**raw, "encoding": enc, "step": step, "data": data}, T0 + i)
        for i, (enc, step, data) in enumerate([
            ("bgr8", W * 3 + 8, padded.tobytes()),  # padded rows: read exactly
            ("16UC1", W * 2, bytes(W * 2 * H)),  # unsupported encoding
            ("bgr8", W * 3, img.tobytes()[:-1]),  # one byte short
        ])
    ])
    jpeg = {"header": header_msg(T0, "cam"), "format": "jpeg"}
    _write_ros2(tmp_path / "bad_jpeg.mcap", [
        ("/jpeg", "sensor_msgs/msg/CompressedImage", {**jpeg, "data": cv2.imencode(".jpg", img)[1].tobytes()}, T0),
        ("/jpeg", "sensor_msgs/msg/CompressedImage", {**jpeg, "data": b"\xff\xd8 not a jpeg"}, T0 + 1),
    ])
    with DriveReader(path) as reader:
        frames = list(reader.images("/raw", range(3)))
        np.testing.assert_array_equal(frames[0].bgr, img)
        assert frames[1:] == [None, None]
        assert reader.warnings == [
            f"{path}: image 1 of topic /raw does not decode: unsupported encoding '16UC1' "
            "(expected one of ['bgr8', 'mono8', 'rgb8'])",
            f"{path}: image 2 of topic /raw does not decode: bgr8 64x48 with step 192 needs 9216 bytes "
            "(step >= 192), got 9215",
        ]
    with DriveReader(tmp_path / "bad_jpeg.mcap") as reader:
        good, bad = reader.images("/jpeg", [0, 1])
        assert good.bgr.shape == (H, W, 3) and bad is None
        assert reader.warnings == [
            f"{tmp_path / 'bad_jpeg.mcap'}: image 1 of topic /jpeg does not decode: "
            "13 bytes of format 'jpeg' do not decode as an image"
        ]


def test_schema_that_cannot_be_decoded(tmp_path):
    path = tmp_path / "idl.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start("ros2", "test")
        idl = w.register_schema("sensor_msgs/msg/PointCloud2", "ros2idl", b"module sensor_msgs { ... };")
        json_schema = w.register_schema("my.Status", "jsonschema", b"{}")
        ros1_habit = w.register_schema("sensor_msgs/msg/Image", "ros2msg", b"Header header\nuint32 height")
        w.register_channel("/points", "cdr", idl)
        w.register_channel("/status", "json", json_schema)
        w.register_channel("/image", "cdr", ros1_habit)
        for channel_id in (1, 2, 3):
            w.add_message(channel_id, T0, b"\x00\x01\x00\x00", T0)
        w.finish()
    with DriveReader(path) as reader:
        assert [(t.topic, t.kind) for t in reader.inventory.topics] == [
            ("/image", "image"), ("/points", "cloud"), ("/status", "other"),
        ]
        with pytest.raises(DriveError) as broken:
            reader.stamps("/image")
        assert reader.topic_for("cloud") == "/points"
        with pytest.raises(DriveError) as error:
            list(reader.clouds("/points", [0]))
        with pytest.raises(DriveError, match="topic /status holds my.Status, not"):
            reader.stamps("/status")
    assert str(error.value) == (
        f"{path}: cannot decode topic /points (schema 'sensor_msgs/msg/PointCloud2', schema encoding 'ros2idl', "
        "message encoding 'cdr'); supported: ros2msg/cdr, ros1msg/ros1 and protobuf/protobuf"
    )
    assert str(broken.value).startswith(  # mcap_ros2 parses the schema text at the first decode
        f"{path}: message 0 of topic /image (schema 'sensor_msgs/msg/Image') does not decode: "
        "ValueError: Message definition not found for field \"header\""
    )


def test_topic_with_channels_of_two_schemas(tmp_path):
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start("ros2", "test")
        for name in ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"):
            w.register_channel("/camera", "cdr", w.register_schema(name, "ros2msg", SCHEMAS[name].encode()))
        w.finish()
    with DriveReader(path) as reader:
        (info,) = reader.inventory.topics
        assert (info.schema, info.kind) == ("sensor_msgs/msg/CompressedImage | sensor_msgs/msg/Image", "other")
        assert reader.warnings == [f"{path}: topic /camera has channels of several schemas ({info.schema}); "
                                   "it is not read"]


# ---------------------------------------------------------------------------------------------------- ROS 1

_SEP = "=" * 80
_ROS1_MSG = {  # the public ROS 1 definitions (ros/common_msgs, ros/std_msgs, geometry2), comments stripped
    "std_msgs/Header": "uint32 seq\ntime stamp\nstring frame_id",
    "sensor_msgs/PointField": "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\n"
    "uint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\nstring name\nuint32 offset\nuint8 datatype\nuint32 count",
    "sensor_msgs/PointCloud2": "Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool is_bigendian\n"
    "uint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense",
    "sensor_msgs/Image": "Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data",
    "sensor_msgs/CompressedImage": "Header header\nstring format\nuint8[] data",
    "sensor_msgs/RegionOfInterest": "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify",
    "sensor_msgs/CameraInfo": "Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] D\n"
    "float64[9] K\nfloat64[9] R\nfloat64[12] P\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation",
    "geometry_msgs/TransformStamped": "Header header\nstring child_frame_id\nTransform transform",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
}
_ROS1_DEPS = {
    "sensor_msgs/PointCloud2": ["std_msgs/Header", "sensor_msgs/PointField"],
    "sensor_msgs/Image": ["std_msgs/Header"],
    "sensor_msgs/CompressedImage": ["std_msgs/Header"],
    "sensor_msgs/CameraInfo": ["std_msgs/Header", "sensor_msgs/RegionOfInterest"],
    "tf2_msgs/TFMessage": ["geometry_msgs/TransformStamped", "std_msgs/Header", "geometry_msgs/Transform",
                           "geometry_msgs/Vector3", "geometry_msgs/Quaternion"],
}


def _ros1_class(type_name: str):
    text = "\n".join([_ROS1_MSG[type_name], *(f"{_SEP}\nMSG: {d}\n{_ROS1_MSG[d]}" for d in _ROS1_DEPS[type_name])])
    return generate_dynamic(type_name, text)


def _ros1_header(msg, stamp_ns: int, frame_id: str) -> None:
    msg.header.stamp.secs, msg.header.stamp.nsecs = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = frame_id


@pytest.fixture(scope="module")
def ros1(tmp_path_factory):
    rng = np.random.default_rng(11)
    pc2 = _ros1_class("sensor_msgs/PointCloud2")
    image, compressed = _ros1_class("sensor_msgs/Image"), _ros1_class("sensor_msgs/CompressedImage")
    info, tf = _ros1_class("sensor_msgs/CameraInfo"), _ros1_class("tf2_msgs/TFMessage")
    truth = {"T": _random_rigid(rng), "points": [_random_points(rng, LAYOUTS["velodyne"], 300) for _ in range(2)],
             "image": _image(rng)}
    truth["points"][0]["y"][::5] = np.nan
    path = tmp_path_factory.mktemp("ros1") / "drive.mcap"
    with open(path, "wb") as f, Ros1Writer(f, chunk_size=16 * 1024) as w:
        msg = tf["tf2_msgs/TFMessage"]()
        stamped = tf["geometry_msgs/TransformStamped"]()
        _ros1_header(stamped, T0, "base_link")
        stamped.child_frame_id = "velodyne"
        t, q = truth["T"][:3, 3], matrix_to_quaternion_xyzw(truth["T"][:3, :3])
        (stamped.transform.translation.x, stamped.transform.translation.y, stamped.transform.translation.z) = t
        r = stamped.transform.rotation
        r.x, r.y, r.z, r.w = q
        msg.transforms = [stamped]
        w.write_message("/tf_static", msg, log_time=T0, publish_time=T0)
        for i, points in enumerate(truth["points"]):
            s = T0 + i * 100_000_000
            cloud = pc2["sensor_msgs/PointCloud2"]()
            _ros1_header(cloud, s, "velodyne")
            cloud.height, cloud.width, cloud.point_step = 1, len(points), points.dtype.itemsize
            cloud.row_step, cloud.is_dense = len(points) * points.dtype.itemsize, False
            cloud.fields = [pc2["sensor_msgs/PointField"](**f) for f in fields_from_dtype(points.dtype)]
            cloud.data = points.tobytes()
            w.write_message("/velodyne_points", cloud, log_time=s + LATENCY, publish_time=s + LATENCY)

            camera = info["sensor_msgs/CameraInfo"]()
            _ros1_header(camera, s, "camera_optical")
            camera.height, camera.width, camera.distortion_model = H, W, "plumb_bob"
            camera.D, camera.K = D.tolist(), K.reshape(-1).tolist()
            w.write_message("/camera/camera_info", camera, log_time=s + LATENCY, publish_time=s + LATENCY)

            raw = image["sensor_msgs/Image"]()
            _ros1_header(raw, s, "camera_optical")
            raw.height, raw.width, raw.encoding, raw.step = H, W, "rgb8", W * 3
            raw.data = np.ascontiguousarray(truth["image"][..., ::-1]).tobytes()
            w.write_message("/camera/image_raw", raw, log_time=s + LATENCY, publish_time=s + LATENCY)

            png = compressed["sensor_msgs/CompressedImage"]()
            _ros1_header(png, s, "camera_optical")
            png.format, png.data = "png", cv2.imencode(".png", truth["image"])[1].tobytes()
            w.write_message("/camera/image_raw/compressed", png, log_time=s + LATENCY, publish_time=s + LATENCY)
    return path, truth


def test_ros1_profile(ros1):
    path, truth = ros1
    with DriveReader(path) as reader:
        inv = reader.inventory
        assert inv.profile == "ros1" and reader.warnings == []
        assert {t.topic: (t.schema, t.message_encoding, t.count, t.kind) for t in inv.topics} == {
            "/tf_static": ("tf2_msgs/TFMessage", "ros1", 1, "transforms"),
            "/velodyne_points": ("sensor_msgs/PointCloud2", "ros1", 2, "cloud"),
            "/camera/camera_info": ("sensor_msgs/CameraInfo", "ros1", 2, "camera_info"),
            "/camera/image_raw": ("sensor_msgs/Image", "ros1", 2, "image"),
            "/camera/image_raw/compressed": ("sensor_msgs/CompressedImage", "ros1", 2, "image"),
        }
        lidar = reader.topic_for("cloud")
        assert reader.stamps(lidar) == [Stamp(i, T0 + i * 100_000_000 + LATENCY, T0 + i * 100_000_000, "velodyne")
                                        for i in range(2)]
        clouds = list(reader.clouds(lidar, [0, 1]))
        raw = list(reader.images("/camera/image_raw", [0, 1]))
        png = list(reader.images("/camera/image_raw/compressed", [1]))
        intrinsics = reader.camera_info("/camera/camera_info")
        ((parent, child, T),) = reader.static_transforms()
    for cloud, points in zip(clouds, truth["points"]):
        xyz = _xyz(points)
        finite = np.isfinite(xyz).all(axis=1)
        assert cloud.xyz.tobytes() == xyz[finite].tobytes() and cloud.dropped_points == (~finite).sum()
    assert clouds[0].dropped_points == 60
    for frame in [*raw, *png]:
        np.testing.assert_array_equal(frame.bgr, truth["image"])
    assert png[0].stamp == Stamp(1, T0 + 100_000_000 + LATENCY, T0 + 100_000_000, "camera_optical")
    assert intrinsics.K.tolist() == K.tolist() and intrinsics.D.tolist() == D.tolist()
    assert (intrinsics.frame_id, intrinsics.width, intrinsics.height) == ("camera_optical", W, H)
    assert (parent, child) == ("base_link", "velodyne")
    np.testing.assert_allclose(T, truth["T"], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------------- Foxglove

# PackedElementField.NumericType (foxglove numbering) -> numpy type of the same values.
_FOXGLOVE_TYPES = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}


def _foxglove_cloud(xyz: np.ndarray, numeric_type: int, stamp_ns: int, extra_u8: bool = True) -> PointCloud:
    """x, y, z of one numeric type, then (optionally) a UINT8 intensity, packed."""
    code = _FOXGLOVE_TYPES[numeric_type]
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


@pytest.fixture(scope="module")
def foxglove(tmp_path_factory):
    rng = np.random.default_rng(5)
    truth = {"image": _image(rng), "T": [_random_rigid(rng) for _ in range(3)], "xyz": {}}
    path = tmp_path_factory.mktemp("foxglove") / "drive.mcap"
    with open(path, "wb") as f, ProtobufWriter(f, chunk_size=16 * 1024) as w:
        for numeric_type, code in _FOXGLOVE_TYPES.items():
            info = np.iinfo(code) if np.dtype(code).kind in "iu" else None
            lo, hi = (info.min, info.max) if info else (-50.0, 50.0)
            xyz = rng.uniform(lo, hi, (40, 3)).astype(code)
            if info is None:
                xyz[3] = np.nan
            truth["xyz"][numeric_type] = xyz
            for i in range(2):
                s = T0 + i * 100_000_000
                w.write_message(f"/points/type{numeric_type}", _foxglove_cloud(xyz, numeric_type, s),
                                log_time=s + LATENCY, publish_time=s + LATENCY)
        posed = _foxglove_cloud(truth["xyz"][7], 7, T0, extra_u8=False)
        posed.pose.position.x, posed.pose.position.z = 1.5, -2.0
        posed.pose.orientation.w = 1.0
        w.write_message("/points/posed", posed, log_time=T0, publish_time=T0)
        empty = PointCloud(frame_id="lidar", point_stride=12)
        w.write_message("/points/empty", empty, log_time=T0, publish_time=T0)

        for i, fmt in enumerate(["png", "jpeg"]):
            ext = ".png" if fmt == "png" else ".jpg"
            image = FoxgloveCompressedImage(frame_id="camera_optical", format=fmt,
                                            data=cv2.imencode(ext, truth["image"])[1].tobytes())
            image.timestamp.FromNanoseconds(T0 + i)
            w.write_message("/camera/compressed", image, log_time=T0 + i + LATENCY, publish_time=T0 + i + LATENCY)
        bad = FoxgloveCompressedImage(frame_id="camera_optical", format="jpeg", data=b"garbage")
        w.write_message("/camera/compressed", bad, log_time=T0 + 2 + LATENCY, publish_time=T0 + 2 + LATENCY)
        raw = RawImage(frame_id="camera_optical", width=W, height=H, encoding="mono8", step=W + 3,
                       data=np.pad(truth["image"][..., 2], ((0, 0), (0, 3))).tobytes())
        raw.timestamp.FromNanoseconds(T0)
        w.write_message("/camera/raw", raw, log_time=T0, publish_time=T0)

        calibration = CameraCalibration(frame_id="camera_optical", width=W, height=H, distortion_model="plumb_bob",
                                        D=D.tolist(), K=K.reshape(-1).tolist())
        calibration.timestamp.FromNanoseconds(T0)
        w.write_message("/camera/calibration", calibration, log_time=T0, publish_time=T0)

        def frame_transform(parent, child, T):
            t, q = T[:3, 3], matrix_to_quaternion_xyzw(T[:3, :3])
            msg = FrameTransform(parent_frame_id=parent, child_frame_id=child)
            msg.translation.x, msg.translation.y, msg.translation.z = t
            msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = q
            msg.timestamp.FromNanoseconds(T0)
            return msg

        w.write_message("/tf_static", FrameTransforms(transforms=[
            frame_transform("base_link", "lidar", truth["T"][0]),
            frame_transform("base_link", "camera_optical", truth["T"][1]),
        ]), log_time=T0, publish_time=T0)
        w.write_message("/lidar_mount", frame_transform("base_link", "lidar", truth["T"][2]),
                        log_time=T0 + 1, publish_time=T0 + 1)
    return path, truth


def test_foxglove_inventory(foxglove):
    path, _ = foxglove
    with DriveReader(path) as reader:
        kinds = {t.topic: (t.schema, t.message_encoding, t.kind) for t in reader.inventory.topics}
    assert kinds["/points/type4"] == ("foxglove.PointCloud", "protobuf", "cloud")
    assert kinds["/camera/compressed"] == ("foxglove.CompressedImage", "protobuf", "image")
    assert kinds["/camera/raw"] == ("foxglove.RawImage", "protobuf", "image")
    assert kinds["/camera/calibration"] == ("foxglove.CameraCalibration", "protobuf", "camera_info")
    assert kinds["/tf_static"] == ("foxglove.FrameTransforms", "protobuf", "transforms")
    assert kinds["/lidar_mount"] == ("foxglove.FrameTransform", "protobuf", "transforms")


@pytest.mark.parametrize("numeric_type", sorted(_FOXGLOVE_TYPES))
def test_foxglove_numeric_types(foxglove, numeric_type):
    """Each foxglove NumericType reads as itself (a ROS-numbered map would read UINT8 as INT8, INT16 as UINT16...)."""
    path, truth = foxglove
    with DriveReader(path) as reader:
        topic = f"/points/type{numeric_type}"
        stamps = reader.stamps(topic)
        clouds = list(reader.clouds(topic, [0, 1]))
    assert stamps == [Stamp(i, T0 + i * 100_000_000 + LATENCY, T0 + i * 100_000_000, "lidar") for i in range(2)]
    expected = truth["xyz"][numeric_type].astype(np.float32)
    finite = np.isfinite(expected).all(axis=1)
    for cloud in clouds:
        assert cloud.xyz.dtype == np.float32 and cloud.dropped_points == (~finite).sum()
        assert cloud.xyz.tobytes() == expected[finite].tobytes()


def test_foxglove_pose_and_empty_cloud(foxglove):
    path, truth = foxglove
    with DriveReader(path) as reader:
        (posed,) = reader.clouds("/points/posed", [0])
        (empty,) = reader.clouds("/points/empty", [0])
    expected = truth["xyz"][7][np.isfinite(truth["xyz"][7]).all(axis=1)] + np.array([1.5, 0.0, -2.0], np.float32)
    np.testing.assert_allclose(posed.xyz, expected, rtol=0, atol=1e-5)
    assert empty.xyz.shape == (0, 3) and empty.dropped_points == 0


def test_foxglove_images_and_calibration(foxglove):
    path, truth = foxglove
    with DriveReader(path) as reader:
        png, jpeg, bad = reader.images("/camera/compressed", range(3))
        (raw,) = reader.images("/camera/raw", [0])
        intrinsics = reader.camera_info(reader.topic_for("camera_info"))
        assert reader.warnings == [f"{path}: image 2 of topic /camera/compressed does not decode: "
                                   "7 bytes of format 'jpeg' do not decode as an image"]
    np.testing.assert_array_equal(png.bgr, truth["image"])
    assert png.stamp == Stamp(0, T0 + LATENCY, T0, "camera_optical") and bad is None
    assert np.abs(jpeg.bgr.astype(int) - truth["image"]).mean() < 4
    np.testing.assert_array_equal(raw.bgr, np.repeat(truth["image"][..., 2:3], 3, axis=2))
    assert intrinsics.K.tolist() == K.tolist() and intrinsics.D.tolist() == D.tolist()
    assert (intrinsics.topic, intrinsics.frame_id) == ("/camera/calibration", "camera_optical")


def test_foxglove_transforms(foxglove):
    path, truth = foxglove
    with DriveReader(path) as reader:
        default = reader.static_transforms()
        only_static = reader.static_transforms("/tf_static")
    # /lidar_mount (logged after /tf_static) replaces base_link -> lidar, as tf2 would.
    assert [(p, c) for p, c, _ in default] == [("base_link", "lidar"), ("base_link", "camera_optical")]
    np.testing.assert_allclose(default[0][2], truth["T"][2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(default[1][2], truth["T"][1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(only_static[0][2], truth["T"][0], rtol=0, atol=1e-12)


def test_foxglove_truncated(foxglove, tmp_path):
    path, _ = foxglove
    cut = _cut(path, tmp_path, fraction=0.6)
    with DriveReader(cut) as reader:
        assert reader.inventory.truncated is not None
        counts = {t.topic: t.count for t in reader.inventory.topics}
        assert counts["/points/type1"] == 2
        assert len(list(reader.clouds("/points/type1", [0, 1]))) == 2
