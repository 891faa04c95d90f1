"""DriveReader on real MCAP files of the three profiles (ROS 2, ROS 1, Foxglove protobuf), written here with the
profile's own writer: inventories, stamps, clouds bit for bit, images, camera models, transforms, and bad messages
(empty clouds, NaN/inf points, images that do not decode, schemas that cannot be decoded)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from mcap.writer import Writer as McapWriter
from mcap_ros1._vendor.genpy.dynamic import generate_dynamic
from mcap_ros1.writer import Writer as Ros1Writer

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import matrix_to_quaternion_xyzw
from pipeline.io.mcap_reader import DriveError, DriveReader, Stamp
from pipeline.io.mcap_writer import DriveWriter
from pipeline.io.pointcloud2 import LAYOUTS, fields_from_dtype
from pipeline.io.ros2_schemas import SCHEMAS, header_msg
from tests.io.mcap_drives import (
    CLOUD_TOPICS,
    FOXGLOVE_TYPES,
    LATENCY,
    T0,
    D,
    H,
    K,
    W,
    finite_xyz,
    random_image,
    write_ros2,
)
from tests.io.test_mcap_writer import random_points, random_rigid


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
        expected = finite_xyz(truth["clouds"][topic][i])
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
    assert warm[1].xyz.tobytes() == finite_xyz(truth["clouds"]["/livox/lidar"][2]).tobytes()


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
        with pytest.raises(DriveError, match=r"choose one with dataset\.image_topic$"):  # ingest names its key
            reader.topic_for("image", option="dataset.image_topic")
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
    write_ros2(path, [("/info", "sensor_msgs/msg/CameraInfo", info, T0)])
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
    img = random_image(rng)
    padded = np.zeros((H, W * 3 + 8), np.uint8)  # bgr8 rows padded by 8 bytes
    padded[:, : W * 3] = img.reshape(H, W * 3)
    padded[:, W * 3:] = 255
    raw = {"header": header_msg(T0, "cam"), "height": H, "width": W, "is_bigendian": 0}
    write_ros2(path, [
        ("/raw", "sensor_msgs/msg/Image", {**raw, "encoding": enc, "step": step, "data": data}, T0 + i)
        for i, (enc, step, data) in enumerate([
            ("bgr8", W * 3 + 8, padded.tobytes()),  # padded rows: read exactly
            ("16UC1", W * 2, bytes(W * 2 * H)),  # unsupported encoding
            ("bgr8", W * 3, img.tobytes()[:-1]),  # one byte short
        ])
    ])
    jpeg = {"header": header_msg(T0, "cam"), "format": "jpeg"}
    write_ros2(tmp_path / "bad_jpeg.mcap", [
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
    truth = {"T": random_rigid(rng), "points": [random_points(rng, LAYOUTS["velodyne"], 300) for _ in range(2)],
             "image": random_image(rng)}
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
        xyz = finite_xyz(points)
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


@pytest.mark.parametrize("numeric_type", sorted(FOXGLOVE_TYPES))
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
