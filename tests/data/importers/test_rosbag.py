"""``calibpipe import rosbag`` (pipeline/data/importers/rosbag.py) on fixture bags written with rosbags' own writers
(tests/io/bag_fixtures.py), ROS 1 and ROS 2: the drive's tf against the bag's static chain, the messages and
``--frames``, ``--initial``, every refusal as a one-line error, and ``calibrate`` on a bag made of a synthetic
drive's messages."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.core.geometry import euler_xyz_to_matrix, make_transform
from pipeline.data.importers.drive_output import CAMERA_INFO_TOPIC, IMAGE_TOPIC, LIDAR_TOPIC, METADATA_NAME
from pipeline.data.importers.rosbag import CAMERA_FRAME, LIDAR_FRAME
from pipeline.io.mcap_reader import DriveReader
from pipeline.io.pointcloud2 import cloud_to_array
from pipeline.io.rosbag_source import EXTRA_HINT
from tests.data.importers.imported_drive import decoded, drive_tf, one_line_error, run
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
    W,
    jpeg,
    require_rosbags,
    ring_points,
    small_bag,
    smooth_image,
)

FORMATS = ("ros1", "db3", "mcap")
SCAN_STAMPS = [T0 + 10 + i * 100_000_000 for i in range(3)]
IMAGE_STAMPS = [T0 + i * 60_000_000 for i in range(5)]
T_OTHER = make_transform(euler_xyz_to_matrix(-1.5, 0.1, -1.4), [0.3, -0.2, 0.1])


@pytest.fixture(scope="module", params=FORMATS)
def bag(request, tmp_path_factory) -> tuple[Path, dict]:
    """3 scans with rings (the second with NaN points), 5 JPEG images, a CameraInfo, /tf_static base_link -> lidar and
    base_link -> camera_optical (ROS 1: frames with a leading /)."""
    rng = np.random.default_rng(5)
    writer = Bag(request.param)
    slash = "/" if writer.ros1 else ""
    truth = {"scans": [ring_points(rng, 100) for _ in range(3)],
             "jpegs": [jpeg(smooth_image(rng)) for _ in range(5)]}
    truth["scans"][1]["y"][::9] = np.nan
    writer.tf("/tf_static", T0 - 5, [(f"{slash}base_link", f"{slash}lidar", T_BASE_LIDAR),
                                     (f"{slash}base_link", f"{slash}camera_optical", T_BASE_CAMERA)])
    writer.camera_info("/camera/camera_info", T0, f"{slash}camera_optical", K, D)
    for stamp, data in zip(IMAGE_STAMPS, truth["jpegs"]):
        writer.compressed("/camera/image/compressed", stamp, f"{slash}camera_optical", data, "jpeg")
    for stamp, points in zip(SCAN_STAMPS, truth["scans"]):
        writer.cloud("/velodyne_points", stamp, f"{slash}lidar", points)
    return writer.write(tmp_path_factory.mktemp(request.param) / "drive"), truth


def imported(bag_path: Path, out: Path, *options: str) -> Path:
    assert run(["import", "rosbag", str(bag_path), "--out", str(out), *options]) == 0
    return out


def initial_file(path: Path, T: np.ndarray = T_OTHER) -> Path:
    path.write_text(yaml.safe_dump({"T_cam_lidar": T.tolist()}))
    return path


# ---------------------------------------------------------------------------------------------------- the drive
def test_the_drive_holds_the_bags_static_chain_and_messages(bag, tmp_path: Path, capsys) -> None:
    path, truth = bag
    out = imported(path, tmp_path / "d.mcap")
    assert capsys.readouterr().err == ""  # no warning
    np.testing.assert_allclose(drive_tf(out), T_CAMERA_LIDAR, rtol=0, atol=1e-9)
    reader = DriveReader(out)
    assert reader.static_transforms()[0][:2] == ("lidar", "camera_optical")  # the leading / dropped
    assert {(t.topic, t.count) for t in reader.inventory.topics} == {
        ("/tf_static", 1), (LIDAR_TOPIC, 3), (IMAGE_TOPIC, 5), (CAMERA_INFO_TOPIC, 5)}
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == SCAN_STAMPS
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == IMAGE_STAMPS
    assert [bytes(m.data) for m in decoded(out, IMAGE_TOPIC)] == truth["jpegs"]
    info = reader.camera_info(CAMERA_INFO_TOPIC)
    assert (info.width, info.height, info.frame_id) == (W, H, "camera_optical")
    np.testing.assert_array_equal(info.K, K)
    np.testing.assert_array_equal(info.D, D)
    clouds = decoded(out, LIDAR_TOPIC)
    assert {(c.point_step, c.header.frame_id) for c in clouds} == {(18, "lidar")}  # x y z intensity ring
    for cloud, points in zip(clouds, truth["scans"]):
        finite = np.isfinite(points["y"])
        written = cloud_to_array(cloud)
        for name in ("x", "y", "z", "intensity", "ring"):
            np.testing.assert_array_equal(written[name], points[name][finite])
    with open(out, "rb") as f:
        (record,) = list(make_reader(f).iter_metadata())
    assert record.name == METADATA_NAME and record.metadata["format"] == "rosbag"
    assert record.metadata["source"] == f"rosbag {path.name} (/velodyne_points, /camera/image/compressed)"


def test_frames_count_the_messages_in_record_order(bag, tmp_path: Path) -> None:
    path, _ = bag
    # record order: image 0, scan 0, image 1, scan 1, image 2, image 3, scan 2, image 4
    reader = DriveReader(imported(path, tmp_path / "first.mcap", "--frames", "0:4"))
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == SCAN_STAMPS[:2]
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == IMAGE_STAMPS[:2]
    reader = DriveReader(imported(path, tmp_path / "every.mcap", "--frames", "::2"))
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == SCAN_STAMPS[2:]
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == IMAGE_STAMPS[:3]


def test_initial_wins_over_the_bags_extrinsic_and_says_so(bag, tmp_path: Path, capsys) -> None:
    path, _ = bag
    initial = initial_file(tmp_path / "initial.yaml")
    out = imported(path, tmp_path / "d.mcap", "--initial", str(initial))
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"warning: --initial {initial}: used instead of the bag's "
                                                   "extrinsic (lidar -> camera_optical on /tf_static)"), err
    np.testing.assert_allclose(drive_tf(out), T_OTHER, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------------------- without tf
def test_no_extrinsic_needs_initial(tmp_path: Path, capsys) -> None:
    path = small_bag(tmp_path, "ros1", tf=None)
    out = tmp_path / "d.mcap"
    one_line_error(capsys, 1, ["import", "rosbag", str(path), "--out", str(out)], str(path),
                   "no static transforms", "--initial FILE")
    assert not out.exists()
    imported(path, out, "--initial", str(initial_file(tmp_path / "initial.yaml")))
    assert capsys.readouterr().err == ""  # why the bag has none is moot with --initial
    np.testing.assert_allclose(drive_tf(out), T_OTHER, rtol=0, atol=1e-9)
    assert DriveReader(out).static_transforms()[0][:2] == ("lidar", "camera_optical")  # the messages' frame ids


def test_frames_without_ids_get_default_names(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(1)
    writer = Bag("db3")
    writer.cloud("/points", T0, "", ring_points(rng, 10))
    writer.compressed("/image", T0, "", jpeg(smooth_image(rng)), "jpeg")
    writer.camera_info("/info", T0, "", K, D)
    path = writer.write(tmp_path / "no_ids")
    out = imported(path, tmp_path / "d.mcap", "--initial", str(initial_file(tmp_path / "initial.yaml")))
    err = capsys.readouterr().err.splitlines()
    assert err == [f"warning: {path}: the clouds give no frame_id; the drive names it {LIDAR_FRAME!r}",
                   f"warning: {path}: the CameraInfo and images give no frame_id; the drive names it {CAMERA_FRAME!r}"]
    assert DriveReader(out).static_transforms()[0][:2] == (LIDAR_FRAME, CAMERA_FRAME)


# ---------------------------------------------------------------------------------------------------- layouts
def test_raw_images_become_lossless_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    image = smooth_image(rng)
    writer = Bag("ros1")
    writer.raw("/image_raw", T0, "camera_optical", image, "bgr8")
    writer.cloud("/points", T0 + 1, "lidar", ring_points(rng, 10))
    writer.camera_info("/info", T0, "camera_optical", K, D)
    writer.tf("/tf_static", T0, [("lidar", "camera_optical", T_BASE_CAMERA)])
    out = imported(writer.write(tmp_path / "raw"), tmp_path / "d.mcap")
    (message,) = decoded(out, IMAGE_TOPIC)
    assert message.format == "png"
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(bytes(message.data), np.uint8), cv2.IMREAD_COLOR), image)


def test_zero_header_stamps_are_written_at_record_time(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(3)
    writer = Bag("mcap")
    writer.cloud("/points", 0, "lidar", ring_points(rng, 10))
    writer.compressed("/image", 5, "camera_optical", jpeg(smooth_image(rng)), "jpeg")
    writer.camera_info("/info", 0, "camera_optical", K, D)
    writer.tf("/tf_static", 1, [("lidar", "camera_optical", T_BASE_CAMERA)])
    out = imported(writer.write(tmp_path / "zero"), tmp_path / "d.mcap")
    reader = DriveReader(out)
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == [LATENCY]
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == [5]
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "topic /points has messages with a zero (unset) header stamp" in err[0]


# ---------------------------------------------------------------------------------------------------- refused
def test_two_cloud_topics_need_lidar_topic(tmp_path: Path, capsys) -> None:
    path = small_bag(tmp_path, "mcap", tf="static", clouds=("/points", "/points2"))
    out = tmp_path / "d.mcap"
    one_line_error(capsys, 1, ["import", "rosbag", str(path), "--out", str(out)],
                   "2 PointCloud2 topics (/points, /points2); choose one with --lidar-topic")
    imported(path, out, "--lidar-topic", "/points2")
    np.testing.assert_allclose(drive_tf(out), T_CAMERA_LIDAR, rtol=0, atol=1e-9)
    one_line_error(capsys, 1, ["import", "rosbag", str(path), "--out", str(out), "--force", "--lidar-topic",
                               "/nope"], "no topic '/nope'")


@pytest.mark.parametrize("format", ["ros1", "db3"])
def test_velodyne_packets_alone_are_refused(tmp_path: Path, capsys, format: str) -> None:
    path = small_bag(tmp_path, format, tf="static", clouds=(), packets=("/velodyne_packets",))
    one_line_error(capsys, 1, ["import", "rosbag", str(path), "--out", str(tmp_path / "d.mcap")],
                   "/velodyne_packets (velodyne_msgs/msg/VelodyneScan)", "not decoded")


@pytest.mark.parametrize(("info", "expected"), [
    ({"model": "equidistant", "D": np.zeros(4)}, "distortion model 'equidistant' with 4 coefficients is not "
                                                 "supported"),
    ({"K": np.zeros((3, 3))}, "K is all zero (the camera is not calibrated)"),
    ({"width": 0}, "gives a 0 x 24 image"),
    ({"width": 64}, "image 0 of topic /image has 32 x 24 pixels, expected 64 x 24 as the CameraInfo on /info gives"),
])
def test_a_camera_calibrate_cannot_read_is_refused(tmp_path: Path, capsys, info: dict, expected: str) -> None:
    rng = np.random.default_rng(4)
    writer = Bag("db3")
    writer.cloud("/points", T0, "lidar", ring_points(rng, 10))
    writer.compressed("/image", T0, "camera_optical", jpeg(smooth_image(rng)), "jpeg")
    writer.camera_info("/info", T0, "camera_optical", info.get("K", K), info.get("D", D), width=info.get("width", W),
                       model=info.get("model", "plumb_bob"))
    writer.tf("/tf_static", T0, [("lidar", "camera_optical", T_BASE_CAMERA)])
    path = writer.write(tmp_path / "camera")
    out = tmp_path / "d.mcap"
    one_line_error(capsys, 1, ["import", "rosbag", str(path), "--out", str(out)], str(path), expected)
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["camera"]


def test_bad_paths_and_files_are_one_line_errors(tmp_path: Path, capsys) -> None:
    require_rosbags()  # without it every path is refused for the missing extra first
    out = str(tmp_path / "d.mcap")
    one_line_error(capsys, 1, ["import", "rosbag", str(tmp_path / "nope.bag"), "--out", out], "no such file or folder")
    path = small_bag(tmp_path, "ros1", tf="static")
    bad = tmp_path / "initial.yaml"
    bad.write_text("T_cam_lidar: [[1, 0], [0, 1]]\n")
    one_line_error(capsys, 1, ["import", "rosbag", str(path), "--out", out, "--initial", str(bad)],
                   f"--initial {bad}: T_cam_lidar: expected a finite 4x4 matrix")
    one_line_error(capsys, 2, ["import", "rosbag", str(path), "--out", out, "--frames", "5:"],
                   "selects no frame of the source's 2")


def test_without_rosbags_the_error_names_the_extra(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    one_line_error(capsys, 1, ["import", "rosbag", str(tmp_path / "drive.bag"), "--out", str(tmp_path / "d.mcap")],
                   "needs the rosbags package", EXTRA_HINT)


# ---------------------------------------------------------------------------------------------------- calibrate
def bag_of_drive(drive: Path, format: str, folder: Path) -> Path:
    """The synthetic drive's clouds, images and CameraInfos as a bag, its /tf_static edges as the bag's."""
    writer = Bag(format)
    reader = DriveReader(drive)
    first_ns = None
    with open(drive, "rb") as f:
        for schema, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if schema.name == "tf2_msgs/msg/TFMessage":
                continue
            stamp, frame = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, msg.header.frame_id
            first_ns = stamp if first_ns is None else min(first_ns, stamp)
            if schema.name == "sensor_msgs/msg/PointCloud2":
                writer.cloud(channel.topic, stamp, frame, cloud_to_array(msg), height=msg.height)
            elif schema.name == "sensor_msgs/msg/CompressedImage":
                writer.compressed(channel.topic, stamp, frame, bytes(msg.data), msg.format)
            elif schema.name == "sensor_msgs/msg/CameraInfo":
                writer.camera_info(channel.topic, stamp, frame, np.reshape(msg.k, (3, 3)), np.asarray(msg.d),
                                   width=msg.width, height=msg.height, model=msg.distortion_model)
    writer.tf("/tf_static", first_ns, reader.static_transforms())
    return writer.write(folder / "synthetic")


def test_an_imported_bag_drive_calibrates(drive, tmp_path: Path) -> None:
    path, truth = drive
    bag_path = bag_of_drive(path, "ros1", tmp_path)
    out = imported(bag_path, tmp_path / "imported.mcap")
    T_initial = np.array(truth["T_cam_lidar_initial"]["matrix"])
    np.testing.assert_allclose(drive_tf(out), T_initial, rtol=0, atol=1e-9)
    report = tmp_path / "report.json"
    assert run(["calibrate", str(out), "--no-chain", "--out", str(report)]) == 0
    content = json.loads(report.read_text())
    scans = len(DriveReader(path).stamps(DriveReader(path).topic_for("cloud")))
    assert content["frames"]["scans"] == scans and content["frames"]["pairs"] == scans
    assert content["drive"]["lidar_frame"] == "velodyne" and content["drive"]["camera_frame"] == "pylon_camera_optical"
    np.testing.assert_allclose(content["initial"]["T_cam_lidar"], T_initial, atol=1e-9)
    assert isinstance(content["quality"]["accepted"], bool)
