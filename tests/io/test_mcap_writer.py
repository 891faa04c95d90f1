"""Write a drive MCAP with every message type, read it back through mcap + mcap_ros2, compare."""

from __future__ import annotations

from collections import Counter, defaultdict

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.core.geometry import euler_xyz_to_matrix, make_transform
from pipeline.io.mcap_writer import DriveWriter
from pipeline.io.pointcloud2 import OUSTER_POINT, VELODYNE_XYZIRT, cloud_to_array, fields_from_dtype
from pipeline.io.ros2_schemas import SCHEMAS, ns_from_time_msg, time_msg_from_ns
from pipeline.io.ros2_transforms import rigid_from_tf_message, rigid_to_transform_msg, transform_msg_to_rigid

T0 = 1_717_171_717_000_000_000  # a 2024 epoch time in ns
LATENCY = 7_654_321  # log_time - stamp, ns

TOPIC_TF = "/tf_static"
TOPIC_INFO = "/camera/camera_info"
TOPIC_JPEG = "/camera/image_raw/compressed"
TOPIC_PNG = "/camera/image_png/compressed"
TOPIC_RAW = "/camera/image_raw"
TOPIC_MONO = "/camera/image_mono"
TOPIC_VELO = "/velodyne_points"
TOPIC_OUSTER = "/ouster/points"

K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
D = np.array([-0.3691481, 0.1968681, 0.00135370, 0.00056720, -0.0681100])


def random_rigid(rng: np.random.Generator) -> np.ndarray:
    return make_transform(euler_xyz_to_matrix(*rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-3, 3, 3))


def random_points(rng: np.random.Generator, dtype: np.dtype, n: int) -> np.ndarray:
    pts = np.zeros(n, dtype)
    for name in dtype.names:
        field = dtype[name]
        if field.kind == "f":
            pts[name] = rng.normal(0, 20, n).astype(field)
        else:
            pts[name] = rng.integers(0, np.iinfo(field).max, n, dtype=field, endpoint=True)
    return pts


def _smooth_image(rng: np.random.Generator, h: int = 48, w: int = 64) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([xx * 255 // w, yy * 255 // h, (xx + yy) * 127 // (h + w)], axis=-1)
    return (img + rng.integers(0, 3, img.shape)).clip(0, 255).astype(np.uint8)


@pytest.fixture
def drive(tmp_path, rng, request):
    """A drive with 2 TF pairs, 3 camera frames (info + jpeg + png + bgr8 + mono8 each), 3 Velodyne
    clouds and 2 organised Ouster clouds."""
    compression = getattr(request, "param", "zstd")
    T_base_lidar, T_base_cam = random_rigid(rng), random_rigid(rng)
    images = [_smooth_image(rng) for _ in range(3)]
    velo = [random_points(rng, VELODYNE_XYZIRT, 500) for _ in range(3)]
    velo[1]["x"][::7] = np.nan  # not dense
    ouster = [random_points(rng, OUSTER_POINT, 16 * 32) for _ in range(2)]
    stamps = {
        "cam": [T0 + i * 33_333_333 for i in range(3)],
        "velo": [T0 + 5 + i * 100_000_000 for i in range(3)],
    }
    path = tmp_path / f"drive_{compression}.mcap"
    with DriveWriter(path, compression=compression, chunk_size=64 * 1024) as w:
        w.write_tf_static(
            [("base_link", "velodyne", T_base_lidar), ("base_link", "camera_optical", T_base_cam)],
            stamp_ns=T0 - 1,
            log_time_ns=T0,
        )
        for i, img in enumerate(images):
            s = stamps["cam"][i]
            h, wd = img.shape[:2]
            w.write_camera_info(TOPIC_INFO, s, s + LATENCY, "camera_optical", wd, h, K, D)
            w.write_compressed_image(TOPIC_JPEG, s, s + LATENCY, "camera_optical", img, format="jpeg")
            w.write_compressed_image(TOPIC_PNG, s, s + LATENCY, "camera_optical", img, format="png")
            w.write_image(TOPIC_RAW, s, s + LATENCY, "camera_optical", img, encoding="bgr8")
            w.write_image(TOPIC_MONO, s, s + LATENCY, "camera_optical", img[..., 1], encoding="mono8")
        for i, pts in enumerate(velo):
            s = stamps["velo"][i]
            w.write_cloud(TOPIC_VELO, s, s + LATENCY, "velodyne", pts)
        for i, pts in enumerate(ouster):
            s = stamps["velo"][i] + 1
            w.write_cloud(TOPIC_OUSTER, s, s + LATENCY, "os_sensor", pts, height=16)
    truth = {"T": {"velodyne": T_base_lidar, "camera_optical": T_base_cam}, "images": images,
             "velo": velo, "ouster": ouster, "stamps": stamps}
    return path, truth


def _read_all(path):
    by_topic = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            by_topic[channel.topic].append((schema, message, decoded))
    return summary, by_topic


@pytest.mark.parametrize("drive", ["zstd", "lz4", "none"], indirect=True)
def test_drive_round_trip(drive):
    path, truth = drive
    summary, by_topic = _read_all(path)

    expected_counts = {TOPIC_TF: 1, TOPIC_INFO: 3, TOPIC_JPEG: 3, TOPIC_PNG: 3, TOPIC_RAW: 3, TOPIC_MONO: 3,
                       TOPIC_VELO: 3, TOPIC_OUSTER: 2}
    assert {t: len(v) for t, v in by_topic.items()} == expected_counts
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    assert counts == expected_counts
    assert summary.statistics.message_count == sum(expected_counts.values())
    # One schema per type, named as rosbag2 names it, holding the exact text.
    assert sorted(s.name for s in summary.schemas.values()) == sorted(SCHEMAS)
    for schema in summary.schemas.values():
        assert schema.encoding == "ros2msg" and schema.data.decode() == SCHEMAS[schema.name]
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}

    # Three clocks: header stamp exact, log_time = stamp + latency, publish_time = log_time, sequence 0..n-1.
    for topic, items in by_topic.items():
        assert [m.sequence for _, m, _ in items] == list(range(len(items)))
        for _, message, decoded in items:
            assert message.publish_time == message.log_time
            if topic != TOPIC_TF:
                assert message.log_time - ns_from_time_msg(decoded.header.stamp) == LATENCY
    cam_stamps = [ns_from_time_msg(d.header.stamp) for _, _, d in by_topic[TOPIC_RAW]]
    assert cam_stamps == truth["stamps"]["cam"]
    assert [ns_from_time_msg(d.header.stamp) for _, _, d in by_topic[TOPIC_VELO]] == truth["stamps"]["velo"]

    # TF: parent/child/stamp and the 4x4 back to 1e-12.
    (tf,) = [d for _, _, d in by_topic[TOPIC_TF]]
    tfs = rigid_from_tf_message(tf)
    assert [(p, c, s) for p, c, _, s in tfs] == [
        ("base_link", "velodyne", T0 - 1),
        ("base_link", "camera_optical", T0 - 1),
    ]
    for _, child, T, _ in tfs:
        np.testing.assert_allclose(T, truth["T"][child], rtol=0, atol=1e-12)

    # CameraInfo: k, d exact; r identity; p = [K|0].
    for (_, _, info), img in zip(by_topic[TOPIC_INFO], truth["images"]):
        assert (info.height, info.width, info.distortion_model) == (*img.shape[:2], "plumb_bob")
        assert info.k == K.reshape(-1).tolist() and info.d == D.tolist()
        assert info.r == np.eye(3).reshape(-1).tolist()
        assert info.p == np.hstack([K, np.zeros((3, 1))]).reshape(-1).tolist()
        assert info.header.frame_id == "camera_optical"

    # Images: jpeg decodes to the right shape (and close), png and raw exact.
    for (_, _, jpg), (_, _, png), (_, _, raw), (_, _, mono), img in zip(
        by_topic[TOPIC_JPEG], by_topic[TOPIC_PNG], by_topic[TOPIC_RAW], by_topic[TOPIC_MONO], truth["images"]
    ):
        assert jpg.format == "jpeg" and png.format == "png"
        decoded = cv2.imdecode(np.frombuffer(jpg.data, np.uint8), cv2.IMREAD_COLOR)
        assert decoded.shape == img.shape
        assert np.abs(decoded.astype(int) - img).mean() < 4
        np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(png.data, np.uint8), cv2.IMREAD_COLOR), img)
        assert (raw.encoding, raw.height, raw.width) == ("bgr8", 48, 64)
        assert (raw.step, raw.is_bigendian) == (64 * 3, 0)
        assert raw.data == img.tobytes()
        assert (mono.encoding, mono.step) == ("mono8", 64) and mono.data == img[..., 1].tobytes()

    # Clouds: both layouts exact, fields lists and point_step as the layout, organised height kept.
    for (_, _, cloud), pts in zip(by_topic[TOPIC_VELO], truth["velo"]):
        assert cloud.point_step == 22 and (cloud.height, cloud.width) == (1, 500)
        assert [(f.name, f.offset, f.datatype, f.count) for f in cloud.fields] == [
            tuple(f.values()) for f in fields_from_dtype(VELODYNE_XYZIRT)
        ]
        back = cloud_to_array(cloud)
        assert back.dtype == VELODYNE_XYZIRT
        assert back.tobytes() == pts.tobytes()  # exact, NaNs included
    assert [c.is_dense for _, _, c in by_topic[TOPIC_VELO]] == [True, False, True]
    for (_, _, cloud), pts in zip(by_topic[TOPIC_OUSTER], truth["ouster"]):
        assert cloud.point_step == 48 and (cloud.height, cloud.width, cloud.row_step) == (16, 32, 32 * 48)
        assert [f.name for f in cloud.fields] == list(OUSTER_POINT.names)
        assert [f.offset for f in cloud.fields] == [0, 4, 8, 16, 20, 24, 26, 28, 32]
        back = cloud_to_array(cloud)
        assert back.dtype == OUSTER_POINT
        np.testing.assert_array_equal(back, pts)
        assert cloud.header.frame_id == "os_sensor"


def test_stamp_conversion_exact_and_negative():
    for ns in (0, 1, 999_999_999, 1_000_000_000, T0 + 123_456_789, -1, -1_500_000_000):
        msg = time_msg_from_ns(ns)
        assert 0 <= msg["nanosec"] < 1_000_000_000
        assert ns_from_time_msg(msg) == ns
    assert time_msg_from_ns(-1) == {"sec": -1, "nanosec": 999_999_999}
    with pytest.raises(TypeError):
        time_msg_from_ns(1.7e18)
    with pytest.raises(ValueError):
        time_msg_from_ns(2**31 * 1_000_000_000)


def test_negative_stamp_decodes_with_embedded_int32_time(tmp_path):
    # mcap_ros2's built-in Time is uint32 sec; the embedded schema text must win.
    path = tmp_path / "neg.mcap"
    with DriveWriter(path) as w:
        w.write_image(TOPIC_MONO, -1_500_000_000, 10, "cam", np.zeros((2, 3), np.uint8), encoding="mono8")
    _, by_topic = _read_all(path)
    assert ns_from_time_msg(by_topic[TOPIC_MONO][0][2].header.stamp) == -1_500_000_000


def test_transform_msg_round_trip_and_validation(rng):
    for _ in range(20):
        T = random_rigid(rng)
        msg = rigid_to_transform_msg(T)
        assert msg["rotation"]["w"] >= 0
        np.testing.assert_allclose(transform_msg_to_rigid(msg), T, rtol=0, atol=1e-12)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError):
        rigid_to_transform_msg(bad)
    with pytest.raises(ValueError):
        rigid_to_transform_msg(np.diag([1.0, 1.0, -1.0, 1.0]))  # a reflection


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="compression"):
        DriveWriter(tmp_path / "x.mcap", compression="gzip")
    with DriveWriter(tmp_path / "y.mcap") as w:
        w.write_image(TOPIC_RAW, 1, 2, "cam", np.zeros((2, 3, 3), np.uint8))
        with pytest.raises(ValueError, match="already holds"):
            w.write_compressed_image(TOPIC_RAW, 1, 2, "cam", np.zeros((2, 3, 3), np.uint8))
        with pytest.raises(ValueError, match="mono8"):
            w.write_image(TOPIC_MONO, 1, 2, "cam", np.zeros((2, 3, 3), np.uint8), encoding="mono8")
        with pytest.raises(ValueError, match="K"):
            w.write_camera_info(TOPIC_INFO, 1, 2, "cam", 3, 2, np.eye(2), D)
        with pytest.raises(TypeError):
            w.write_cloud(TOPIC_VELO, 1.5, 2, "velodyne", np.zeros(3, VELODYNE_XYZIRT))
        with pytest.raises(ValueError, match="frame"):
            w.write_tf_static([("base_link", "base_link", np.eye(4))], 1, 2)
    # The file written before the errors is still a complete, readable MCAP.
    summary, by_topic = _read_all(tmp_path / "y.mcap")
    assert Counter({t: len(v) for t, v in by_topic.items()}) == Counter({TOPIC_RAW: 1})
    assert summary.statistics.message_count == 1
