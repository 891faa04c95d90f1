"""Reading ROS 1 bags and ROS 2 bag folders (pipeline/io/rosbag_source.py) from fixture bags written with rosbags' own
writers: ROS 1 (uncompressed, lz4 and bz2 chunks) and ROS 2 (sqlite3 and mcap storage)."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.core.geometry import make_transform
from pipeline.errors import InputError
from pipeline.io.rosbag_source import EXTRA_HINT, BagError, EncodedImage, Scan, open_bag
from tests.io.bag_fixtures import (
    LATENCY,
    T0,
    T_BASE_CAMERA,
    T_BASE_LIDAR,
    T_CAMERA_LIDAR,
    Bag,
    D,
    H,
    K,
    Ros1Reader,
    W,
    jpeg,
    require_rosbags,
    ring_points,
    small_bag,
    smooth_image,
)

FORMATS = ("ros1", "ros1-lz4", "ros1-bz2", "db3", "mcap")
XYZ_ONLY = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4", "<f4", "<f4"], "offsets": [0, 4, 8],
                     "itemsize": 16})  # padded to 16 bytes
XYZ_F64_BIG = np.dtype([("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("intensity", ">u2")])


def one_line_error(excinfo: pytest.ExceptionInfo, path: Path | str) -> str:
    text = str(excinfo.value)
    assert "\n" not in text and text.startswith(str(path)), text
    assert isinstance(excinfo.value, InputError)
    return text


# ---------------------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", params=FORMATS)
def full_bag(request, tmp_path_factory):
    """Three velodyne scans (the second with NaN/inf), three JPEG CompressedImages, two CameraInfos (the first is the
    one read), /tf_static with base_link -> lidar and base_link -> camera_optical (ROS 1 frames with a leading /)."""
    rng = np.random.default_rng(11)
    bag = Bag(request.param)
    slash = "/" if bag.ros1 else ""
    truth = {"scans": [ring_points(rng, 200) for _ in range(3)], "images": [smooth_image(rng) for _ in range(3)],
             "scan_stamps": [T0 + 10 + i * 100_000_000 for i in range(3)],
             "image_stamps": [T0 + i * 66_666_666 for i in range(3)]}
    bad = truth["scans"][1]
    bad["x"][::7] = np.nan
    bad["z"][3::11] = np.inf
    truth["jpegs"] = [jpeg(img) for img in truth["images"]]
    bag.tf("/tf_static", T0 - 5, [(f"{slash}base_link", f"{slash}lidar", T_BASE_LIDAR),
                                  (f"{slash}base_link", "camera_optical", T_BASE_CAMERA)])
    bag.camera_info("/camera/camera_info", T0, "camera_optical", K, D)
    bag.camera_info("/camera/camera_info", T0 + 1, "camera_optical", 2 * K, 2 * D)
    for stamp, data in zip(truth["image_stamps"], truth["jpegs"]):
        bag.compressed("/camera/image_raw/compressed", stamp, "camera_optical", data, "jpeg")
    for stamp, points in zip(truth["scan_stamps"], truth["scans"]):
        bag.cloud("/velodyne_points", stamp, f"{slash}lidar", points)
    return bag.write(tmp_path_factory.mktemp(request.param) / "drive"), truth


@pytest.fixture(scope="module", params=["ros1", "db3"])
def raw_bag(request, tmp_path_factory):
    """A bag of raw Image topics (bgr8, rgb8 with row padding, mono8, an unsupported bayer one) and clouds of two
    other layouts (xyz only, padded; big-endian float64 with a uint16 intensity, organised 2 x 4)."""
    rng = np.random.default_rng(3)
    bag = Bag(request.param)
    image = smooth_image(rng)
    xyz_only = np.zeros(6, XYZ_ONLY)
    big = np.zeros(8, XYZ_F64_BIG)
    for points in (xyz_only, big):
        for axis in "xyz":
            points[axis] = rng.normal(0, 5, points.size)
    big["intensity"] = rng.integers(0, 65535, big.size)
    bag.raw("/bgr", T0, "cam", image, "bgr8")
    bag.raw("/rgb", T0, "cam", image[..., ::-1], "rgb8", pad=5)
    bag.raw("/mono", T0, "cam", image[..., 1], "mono8")
    bag.raw("/bayer", T0, "cam", image[..., 1], "bayer_rggb8")
    bag.compressed("/not_an_image", T0, "cam", b"hello, not an image", "jpeg")
    bag.camera_info("/info", T0, "", K, D)
    bag.cloud("/xyz", T0 + 1, "lidar", xyz_only)
    bag.cloud("/big", T0 + 2, "lidar", big, height=2)
    return bag.write(tmp_path_factory.mktemp(request.param) / "raw"), {"image": image, "xyz_only": xyz_only, "big": big}


# ---------------------------------------------------------------------------------------------------------- full bags
def test_topics_are_chosen_and_listed(full_bag):
    path, _ = full_bag
    with open_bag(path) as bag:
        assert bag.format == ("ros1" if path.suffix == ".bag" else "ros2")
        assert (bag.lidar_topic, bag.image_topic, bag.camera_info_topic) == (
            "/velodyne_points", "/camera/image_raw/compressed", "/camera/camera_info")
        kinds = {t.topic: (t.msgtype, t.count, t.kind) for t in bag.topics}
        assert kinds == {
            "/camera/camera_info": ("sensor_msgs/msg/CameraInfo", 2, "camera_info"),
            "/camera/image_raw/compressed": ("sensor_msgs/msg/CompressedImage", 3, "image"),
            "/tf_static": ("tf2_msgs/msg/TFMessage", 1, "transforms"),
            "/velodyne_points": ("sensor_msgs/msg/PointCloud2", 3, "cloud"),
        }
        assert [t.topic for t in bag.topics] == sorted(kinds)


def test_scans_keep_the_fields_and_drop_non_finite_points(full_bag):
    path, truth = full_bag
    with open_bag(path) as bag:
        scans = list(bag.scans())
    assert [s.index for s in scans] == [0, 1, 2]
    assert [s.stamp_ns for s in scans] == truth["scan_stamps"]
    assert [s.log_time_ns for s in scans] == [s + LATENCY for s in truth["scan_stamps"]]
    for scan, points in zip(scans, truth["scans"]):
        finite = np.isfinite(points["x"]) & np.isfinite(points["y"]) & np.isfinite(points["z"])
        assert scan.frame_id.lstrip("/") == "lidar"
        assert scan.dropped_points == int((~finite).sum())
        assert scan.xyz.dtype == np.float32 and scan.xyz.shape == (finite.sum(), 3)
        np.testing.assert_array_equal(scan.xyz, np.stack([points[a][finite] for a in "xyz"], axis=1))
        assert scan.intensity.dtype == np.float32
        np.testing.assert_array_equal(scan.intensity, points["intensity"][finite])
        assert scan.ring.dtype == np.int16
        np.testing.assert_array_equal(scan.ring, points["ring"][finite])
    assert scans[1].dropped_points > 0 and scans[0].dropped_points == 0


def test_compressed_images_pass_through_unchanged(full_bag):
    path, truth = full_bag
    with open_bag(path) as bag:
        images = list(bag.images())
    assert [i.data for i in images] == truth["jpegs"]
    assert {(i.format, i.encoding, i.frame_id) for i in images} == {("jpeg", "compressed", "camera_optical")}
    assert [i.stamp_ns for i in images] == truth["image_stamps"]
    assert [i.index for i in images] == [0, 1, 2]


def test_records_merge_scans_and_images_in_record_time_order(full_bag):
    path, truth = full_bag
    with open_bag(path) as bag:
        records = list(bag.records())
    assert [r.log_time_ns for r in records] == sorted(r.log_time_ns for r in records)
    assert [r.index for r in records if isinstance(r, Scan)] == [0, 1, 2]
    assert [r.data for r in records if isinstance(r, EncodedImage)] == truth["jpegs"]


def test_scans_and_images_can_be_read_interleaved(full_bag):
    path, truth = full_bag
    with open_bag(path) as bag:
        pairs = list(zip(bag.scans(), bag.images()))
        assert [s.stamp_ns for s, _ in pairs] == truth["scan_stamps"]
        assert [i.data for _, i in pairs] == truth["jpegs"]
        again = next(bag.scans())  # a finished or abandoned iteration gives its reader back
        np.testing.assert_array_equal(again.xyz, pairs[0][0].xyz)


def test_camera_info_is_the_first_message(full_bag):
    path, _ = full_bag
    with open_bag(path) as bag:
        info = bag.camera_info()
        assert bag.camera_info() is info
    assert (info.topic, info.frame_id, info.width, info.height, info.distortion_model) == (
        "/camera/camera_info", "camera_optical", W, H, "plumb_bob")
    assert info.stamp_ns == T0
    np.testing.assert_array_equal(info.K, K)
    np.testing.assert_array_equal(info.D, D)


def test_extrinsic_composes_the_two_edge_static_chain(full_bag):
    path, _ = full_bag
    with open_bag(path) as bag:
        extrinsic = bag.extrinsic()
        assert bag.warnings == []
    assert extrinsic.lidar_frame.lstrip("/") == "lidar" and extrinsic.camera_frame == "camera_optical"
    assert extrinsic.topics == ("/tf_static",)
    np.testing.assert_allclose(extrinsic.T_camera_lidar, T_CAMERA_LIDAR, atol=1e-9, rtol=0)


# ---------------------------------------------------------------------------------------------------------- layouts
def test_raw_images_become_lossless_png(raw_bag):
    path, truth = raw_bag
    image = truth["image"]
    for topic, encoding, expected in (("/bgr", "bgr8", image), ("/rgb", "rgb8", image), ("/mono", "mono8", None)):
        with open_bag(path, lidar_topic="/xyz", image_topic=topic) as bag:
            (record,) = list(bag.images())
        assert (record.format, record.encoding) == ("png", encoding) and record.data.startswith(b"\x89PNG")
        decoded = cv2.imdecode(np.frombuffer(record.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if expected is None:
            np.testing.assert_array_equal(decoded, image[..., 1])  # one channel
        else:
            np.testing.assert_array_equal(decoded, expected)


def test_clouds_without_intensity_or_ring_and_other_layouts(raw_bag):
    path, truth = raw_bag
    with open_bag(path, lidar_topic="/xyz", image_topic="/bgr") as bag:
        (scan,) = list(bag.scans())
    points = truth["xyz_only"]
    np.testing.assert_array_equal(scan.xyz, np.stack([points[a] for a in "xyz"], axis=1))
    np.testing.assert_array_equal(scan.intensity, np.zeros(points.size, np.float32))
    assert scan.intensity.dtype == np.float32 and scan.ring is None
    with open_bag(path, lidar_topic="/big", image_topic="/bgr") as bag:
        (scan,) = list(bag.scans())
    points = truth["big"]
    np.testing.assert_array_equal(scan.xyz, np.stack([points[a] for a in "xyz"], axis=1).astype(np.float32))
    np.testing.assert_array_equal(scan.intensity, points["intensity"].astype(np.float32))
    assert scan.ring is None and scan.xyz.shape == (8, 3)


def test_images_that_cannot_be_carried_are_one_line_errors(raw_bag):
    path, _ = raw_bag
    with open_bag(path, lidar_topic="/xyz", image_topic="/bayer") as bag, pytest.raises(BagError) as excinfo:
        next(bag.images())
    assert "image 0 of topic /bayer" in one_line_error(excinfo, path) and "bayer_rggb8" in str(excinfo.value)
    with open_bag(path, lidar_topic="/xyz", image_topic="/not_an_image") as bag, pytest.raises(BagError) as excinfo:
        next(bag.records())  # the scan comes later in record time
    assert "neither JPEG nor PNG" in one_line_error(excinfo, path)


def test_several_images_topics_need_the_option(raw_bag):
    path, _ = raw_bag
    with pytest.raises(BagError) as excinfo:
        open_bag(path, lidar_topic="/xyz")
    text = one_line_error(excinfo, path)
    assert "5 Image/CompressedImage topics (/bayer, /bgr, /mono, /not_an_image, /rgb)" in text
    assert "--image-topic" in text


def test_the_camera_frame_falls_back_to_the_image_frame(raw_bag):
    path, _ = raw_bag
    with open_bag(path, lidar_topic="/xyz", image_topic="/bgr") as bag:
        assert bag.camera_info().frame_id == ""
        assert bag.extrinsic() is None
        assert len(bag.warnings) == 1 and "no static transforms" in bag.warnings[0]


# ---------------------------------------------------------------------------------------------------------- transforms
@pytest.mark.parametrize("format", ["ros1", "mcap"])
def test_extrinsic_from_static_edges_on_tf(tmp_path, format):
    with open_bag(small_bag(tmp_path, format, tf="dynamic")) as bag:
        extrinsic = bag.extrinsic()
        assert bag.warnings == []
    assert extrinsic.topics == ("/tf",)
    np.testing.assert_allclose(extrinsic.T_camera_lidar, T_CAMERA_LIDAR, atol=1e-9, rtol=0)


def test_extrinsic_from_a_ros1_tf_message_of_the_older_tf_package(tmp_path):
    rng = np.random.default_rng(4)
    bag = Bag("ros1")
    bag.cloud("/points", T0, "/velodyne", ring_points(rng, 5))
    bag.compressed("/image", T0, "/camera", jpeg(smooth_image(rng)), "jpeg")
    bag.camera_info("/info", T0, "/camera", K, D)
    for i in range(2):
        bag.tf("/tf", T0 + i, [("/base_link", "/velodyne", T_BASE_LIDAR), ("/base_link", "/camera", T_BASE_CAMERA)],
               msgtype="tf/msg/tfMessage")
    with open_bag(bag.write(tmp_path / "old_tf")) as source:
        assert {t.topic: t.kind for t in source.topics}["/tf"] == "transforms"
        extrinsic = source.extrinsic()
    assert (extrinsic.lidar_frame, extrinsic.camera_frame, extrinsic.topics) == ("/velodyne", "/camera", ("/tf",))
    np.testing.assert_allclose(extrinsic.T_camera_lidar, T_CAMERA_LIDAR, atol=1e-9, rtol=0)


def test_no_transforms_gives_none_and_says_why(tmp_path):
    path = small_bag(tmp_path, tf=None)
    with open_bag(path) as bag:
        assert bag.extrinsic() is None
        assert bag.extrinsic() is None  # looked up once
        (warning,) = bag.warnings
    assert warning.startswith(str(path)) and "--initial FILE" in warning and "\n" not in warning


def test_a_moving_edge_on_tf_is_not_static(tmp_path):
    with open_bag(small_bag(tmp_path, tf="moving")) as bag:
        assert bag.extrinsic() is None
        (warning,) = bag.warnings
    assert "no chain of static transforms joins 'lidar' to 'camera_optical'" in warning
    assert "frames: base_link, camera_optical" in warning and "--initial FILE" in warning


def test_static_topic_wins_and_tf_fills_in(tmp_path):
    rng = np.random.default_rng(2)
    bag = Bag("db3")
    bag.cloud("/points", T0, "lidar", ring_points(rng, 5))
    bag.compressed("/image", T0, "camera_optical", jpeg(smooth_image(rng)), "jpeg")
    bag.camera_info("/info", T0, "camera_optical", K, D)
    wrong = make_transform(np.eye(3), [9.0, 9.0, 9.0])
    for i in range(2):  # base_link -> lidar only on /tf (static), camera both ways: /tf_static's wins
        bag.tf("/tf", T0 + i, [("base_link", "lidar", T_BASE_LIDAR), ("base_link", "camera_optical", wrong)])
    bag.tf("/tf_static", T0, [("base_link", "camera_optical", T_BASE_CAMERA)])
    with open_bag(bag.write(tmp_path / "mixed")) as source:
        extrinsic = source.extrinsic()
    assert extrinsic.topics == ("/tf", "/tf_static")
    np.testing.assert_allclose(extrinsic.T_camera_lidar, T_CAMERA_LIDAR, atol=1e-9, rtol=0)


# ---------------------------------------------------------------------------------------------------------- topics
def test_two_cloud_topics_need_the_option(tmp_path):
    path = small_bag(tmp_path, clouds=("/points", "/points2"), tf="static")
    with pytest.raises(BagError) as excinfo:
        open_bag(path)
    text = one_line_error(excinfo, path)
    assert "2 PointCloud2 topics (/points, /points2); choose one with --lidar-topic" in text
    with open_bag(path, lidar_topic="/points2") as bag:
        assert bag.lidar_topic == "/points2"
        assert len(list(bag.scans())) == 1
        np.testing.assert_allclose(bag.extrinsic().T_camera_lidar, T_CAMERA_LIDAR, atol=1e-9, rtol=0)


@pytest.mark.parametrize("format", ["ros1", "db3"])
def test_velodyne_packets_alone_are_refused(tmp_path, format):
    path = small_bag(tmp_path, format, clouds=(), packets=("/velodyne_packets",))
    with pytest.raises(BagError) as excinfo:
        open_bag(path)
    text = one_line_error(excinfo, path)
    assert "/velodyne_packets (velodyne_msgs/msg/VelodyneScan)" in text and "not decoded" in text
    with pytest.raises(BagError, match="not decoded"):
        open_bag(path, lidar_topic="/velodyne_packets")


def test_packets_beside_a_cloud_topic_are_ignored(tmp_path):
    with open_bag(small_bag(tmp_path, packets=("/velodyne_packets",))) as bag:
        assert bag.lidar_topic == "/points"
        assert {t.topic: t.kind for t in bag.topics}["/velodyne_packets"] == "packets"


@pytest.mark.parametrize(("kwargs", "expected"), [
    ({"image": False},
     "no Image/CompressedImage topic with messages; topics: /camera_info (sensor_msgs/msg/CameraInfo, 1 message), "
     "/points (sensor_msgs/msg/PointCloud2, 1 message)"),
    ({"info": False}, "no CameraInfo topic with messages"),
    ({"clouds": ()}, "no PointCloud2 topic with messages"),
])
def test_a_missing_kind_is_a_one_line_error(tmp_path, kwargs, expected):
    path = small_bag(tmp_path, **kwargs)
    with pytest.raises(BagError) as excinfo:
        open_bag(path)
    assert expected in one_line_error(excinfo, path)


@pytest.mark.parametrize(("kwargs", "expected"), [
    ({"lidar_topic": "/nope"}, "no topic '/nope' (expected a PointCloud2 topic)"),
    ({"image_topic": "/points"}, "topic /points holds sensor_msgs/msg/PointCloud2, not Image/CompressedImage"),
    ({"camera_info_topic": "/image/compressed"}, "holds sensor_msgs/msg/CompressedImage, not CameraInfo"),
])
def test_a_bad_topic_option_is_a_one_line_error(tmp_path, kwargs, expected):
    path = small_bag(tmp_path)
    with pytest.raises(BagError) as excinfo:
        open_bag(path, **kwargs)
    assert expected in one_line_error(excinfo, path)


# ---------------------------------------------------------------------------------------------------------- paths
def test_a_storage_file_inside_its_folder_opens_the_folder(tmp_path):
    folder = small_bag(tmp_path, "db3")
    (db3,) = folder.glob("*.db3")
    with open_bag(db3) as bag:
        assert bag.format == "ros2" and len(list(bag.scans())) == 1


def test_missing_paths_and_wrong_kinds_are_one_line_errors(tmp_path):
    require_rosbags()
    for path, expected in ((tmp_path / "nope.bag", "no such file or folder"),
                           (tmp_path, "not a ROS 2 bag folder (no metadata.yaml)")):
        with pytest.raises(BagError) as excinfo:
            open_bag(path)
        assert expected in one_line_error(excinfo, path)
    text_file = tmp_path / "notes.txt"
    text_file.write_text("hello")
    with pytest.raises(BagError) as excinfo:
        open_bag(text_file)
    assert "expected a ROS 1 .bag file or a ROS 2 bag folder" in one_line_error(excinfo, text_file)
    active = tmp_path / "drive.bag.active"
    active.write_bytes(b"#ROSBAG V2.0\n")
    with pytest.raises(BagError) as excinfo:
        open_bag(active)
    assert "rosbag reindex" in one_line_error(excinfo, active)


@pytest.mark.parametrize(("format", "kept", "expected"), [
    ("ros1-lz4", 0.5, "cannot open the bag (AnyReaderError: Bag index looks damaged"),
    ("ros1-bz2", 0.9, "`rosbag reindex` may recover it"),
    ("mcap", 0.5, "`mcap recover` may recover it"),
    ("db3", 0.5, "cannot open the bag"),
    ("db3", 0.9, "cannot read topic(s) /points, /image/compressed"),  # the damage is found while reading
])
def test_a_truncated_bag_is_a_one_line_error(tmp_path, format, kept, expected):
    path = small_bag(tmp_path, format, tf="static")
    storage = path if path.is_file() else next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    data = storage.read_bytes()
    storage.write_bytes(data[: int(len(data) * kept)])
    with pytest.raises(BagError) as excinfo:
        with open_bag(path) as bag:
            list(bag.records())
    assert expected in one_line_error(excinfo, path)


@pytest.mark.parametrize("format", ["ros1-lz4", "ros1-bz2"])
def test_a_damaged_chunk_is_a_one_line_error_when_it_is_read(tmp_path, format):
    path = small_bag(tmp_path, format, tf="static")
    with Ros1Reader(path) as reader:
        chunk = max(reader.chunks.values(), key=lambda c: c.datasize)
    data = bytearray(path.read_bytes())
    data[chunk.datapos: chunk.datapos + chunk.datasize] = bytes(range(256)) * (chunk.datasize // 256) + bytes(
        chunk.datasize % 256)
    path.write_bytes(bytes(data))
    with open_bag(path) as bag, pytest.raises(BagError) as excinfo:
        list(bag.records())
    assert "cannot read topic(s) /points, /image/compressed" in one_line_error(excinfo, path)


def test_a_bare_storage_file_is_read_on_its_own(tmp_path):
    folder = small_bag(tmp_path, "mcap", tf="static")
    (mcap,) = folder.glob("*.mcap")
    bare = mcap.rename(tmp_path / "bare.mcap")
    with open_bag(bare) as bag:
        assert bag.format == "ros2" and len(list(bag.records())) == 2
        np.testing.assert_allclose(bag.extrinsic().T_camera_lidar, T_CAMERA_LIDAR, atol=1e-9, rtol=0)


def test_a_corrupt_bag_file_and_database_are_one_line_errors(tmp_path):
    require_rosbags()
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 8)
    with pytest.raises(BagError) as excinfo:
        open_bag(garbage)
    assert "cannot open the bag" in one_line_error(excinfo, garbage)
    folder = small_bag(tmp_path, "db3")
    (db3,) = folder.glob("*.db3")
    db3.write_bytes(b"not a database" * 100)
    with pytest.raises(BagError) as excinfo:
        open_bag(folder)
    assert "cannot open the bag" in one_line_error(excinfo, folder)


def test_without_rosbags_the_error_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    with pytest.raises(BagError) as excinfo:
        open_bag(tmp_path / "drive.bag")
    text = one_line_error(excinfo, tmp_path / "drive.bag")
    assert text.endswith(f"needs the rosbags package (import of rosbags.highlevel halted; None in sys.modules): "
                         f"{EXTRA_HINT}")


def test_closing_closes_the_readers(tmp_path):
    bag = open_bag(small_bag(tmp_path))
    scans = bag.scans()
    next(scans)
    bag.close()
    bag.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        list(bag.images())
