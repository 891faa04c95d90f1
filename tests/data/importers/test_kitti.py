"""``calibpipe import kitti-raw`` and ``kitti-odometry`` on the real KITTI frames (``kitti_layout.py``, beside):
what the drive holds (tf, CameraInfo, stamps, the PNG bytes), the projection against the source calibration, the
shared options, every bad input, and ``calibrate`` on the result."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.cli.importing import KITTI_ODOMETRY_CAMERAS, KITTI_RAW_CAMERAS
from pipeline.core.geometry import transform_points
from pipeline.data.importers.drive_output import CAMERA_INFO_TOPIC, IMAGE_TOPIC, LIDAR_TOPIC, METADATA_NAME
from pipeline.data.importers.kitti import (
    ODOMETRY_CAMERA_FOLDERS,
    RAW_CAMERA_FOLDERS,
    KittiOdometrySource,
    KittiRawSource,
)
from pipeline.data.importers.source import RELATIVE_ORIGIN_NS
from pipeline.data.kitti_odometry import kitti_calibration
from pipeline.io.mcap_reader import DriveReader
from pipeline.io.tf_tree import lookup
from tests.data.importers.imported_drive import one_line_error, run
from tests.data.importers.kitti_layout import (
    CALIB,
    IMAGE_DELAY_NS,
    UDACITY,
    odometry_sequence,
    offset_transform,
    raw_calibration,
    raw_drive,
    stamps,
)


@pytest.fixture(scope="module")
def raw(realdata: Path, tmp_path_factory) -> Path:
    return raw_drive(realdata, tmp_path_factory.mktemp("raw"))


@pytest.fixture(scope="module")
def raw_mcap(raw: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("raw_out") / "drive.mcap"
    assert run(["import", "kitti-raw", str(raw), "--out", str(out), "--vehicle", "kitti_car"]) == 0
    return out


@pytest.fixture(scope="module")
def odometry(realdata: Path, tmp_path_factory) -> Path:
    return odometry_sequence(realdata, tmp_path_factory.mktemp("odometry"))


@pytest.fixture(scope="module")
def odometry_mcap(odometry: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("odometry_out") / "drive.mcap"
    assert run(["import", "kitti-odometry", str(odometry), "--out", str(out)]) == 0
    return out


def drive_extrinsic(path: Path) -> tuple[np.ndarray, DriveReader]:
    reader = DriveReader(path)
    info = reader.camera_info(reader.topic_for("camera_info"))
    cloud = next(reader.clouds(reader.topic_for("cloud"), [0]))
    return lookup(reader.static_transforms(), info.frame_id, cloud.stamp.frame_id), reader


def project_first_cloud(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drive's first cloud (LiDAR frame) and its pixels and in-view mask under the drive's tf and CameraInfo."""
    T, reader = drive_extrinsic(path)
    camera = reader.camera_info(reader.topic_for("camera_info")).camera()
    xyz = next(reader.clouds(reader.topic_for("cloud"), [0])).xyz.astype(np.float64)
    uv, z = camera.project(transform_points(T, xyz))
    return xyz, uv, camera.in_view_mask(uv, z)


def assert_same_pixels(path: Path, P: np.ndarray, width: int, height: int) -> None:
    """The first cloud lands on the pixels that the source's own projection ``P`` (3x4) gives."""
    xyz, uv, inside = project_first_cloud(path)
    h = np.hstack([xyz, np.ones((len(xyz), 1))]) @ P.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv_source = h[:, :2] / h[:, 2:]
    inside_source = (h[:, 2] > 0) & (uv_source[:, 0] >= 0) & (uv_source[:, 0] < width) & (uv_source[:, 1] >= 0) & (
        uv_source[:, 1] < height)
    assert inside.sum() > 15_000  # a KITTI HDL-64E scan puts about 19k points into image_02
    assert np.array_equal(inside, inside_source)
    assert np.abs(uv[inside] - uv_source[inside]).max() < 1e-3


# ---------------------------------------------------------------------------------------------------- kitti-raw
def test_raw_drive_reads_with_no_topic_options(raw_mcap: Path) -> None:
    reader = DriveReader(raw_mcap)
    assert {(t.topic, t.kind, t.count) for t in reader.inventory.topics} == {
        ("/tf_static", "transforms", 1), (LIDAR_TOPIC, "cloud", 10), (IMAGE_TOPIC, "image", 10),
        (CAMERA_INFO_TOPIC, "camera_info", 10)}
    assert reader.inventory.profile == "ros2" and not reader.warnings
    assert [reader.topic_for(kind) for kind in ("cloud", "image", "camera_info")] == [LIDAR_TOPIC, IMAGE_TOPIC,
                                                                                      CAMERA_INFO_TOPIC]
    assert reader.static_transforms()[0][:2] == ("velodyne", "camera_02_optical")  # LiDAR frame -> camera frame


def test_raw_first_cloud_lands_on_the_source_calibrations_pixels(raw_mcap: Path, realdata: Path) -> None:
    P, T_rect0_velo = raw_calibration(realdata)
    assert_same_pixels(raw_mcap, P @ T_rect0_velo, 1242, 375)


def test_raw_tf_is_the_source_calibration_to_1e9(raw_mcap: Path, raw: Path, realdata: Path) -> None:
    T, _ = drive_extrinsic(raw_mcap)
    np.testing.assert_allclose(T, KittiRawSource(raw).calibration.T_cam_lidar, rtol=0, atol=1e-9)
    P, T_rect0_velo = raw_calibration(realdata)  # KITTI prints 7 digits: its product is a few 1e-8 off a rotation
    exact = offset_transform(np.linalg.solve(P[:, :3], P[:, 3])) @ T_rect0_velo
    np.testing.assert_allclose(T, exact, rtol=0, atol=1e-7)
    K = DriveReader(raw_mcap).camera_info(CAMERA_INFO_TOPIC)
    assert (K.width, K.height) == (1242, 375) and not K.D.any()
    np.testing.assert_array_equal(K.K, [[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])


def test_raw_offset_is_exact_not_the_x_baseline_alone(raw: Path, realdata: Path) -> None:
    P, T_rect0_velo = raw_calibration(realdata)
    T = KittiRawSource(raw).calibration.T_cam_lidar
    baseline_only = offset_transform([P[0, 3] / P[0, 0], 0, 0]) @ T_rect0_velo  # pykitti's T2
    gap = np.linalg.norm(T[:3, 3] - baseline_only[:3, 3])
    assert 2e-3 < gap < 4e-3, gap


def test_raw_stamps_are_the_timestamps_to_the_nanosecond(raw_mcap: Path) -> None:
    reader = DriveReader(raw_mcap)
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == stamps(10).tolist()
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == stamps(10, IMAGE_DELAY_NS).tolist()
    assert [s.stamp_ns for s in reader.stamps(CAMERA_INFO_TOPIC)] == stamps(10, IMAGE_DELAY_NS).tolist()
    assert [s.log_time_ns for s in reader.stamps(LIDAR_TOPIC)] == stamps(10).tolist()


def test_raw_png_bytes_pass_through_and_decode(raw_mcap: Path, realdata: Path) -> None:
    with open(raw_mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        messages = list(reader.iter_decoded_messages(topics=[IMAGE_TOPIC]))
    source = realdata / UDACITY / "image_02" / "data"
    for k, (_, _, _, message) in enumerate(messages):
        assert message.format == "png" and bytes(message.data) == (source / f"{k:010d}.png").read_bytes()
    reader = DriveReader(raw_mcap)  # calibrate's reader decodes the png as OpenCV reads the file
    image = next(reader.images(IMAGE_TOPIC, [3]))
    np.testing.assert_array_equal(image.bgr, cv2.imread(str(source / "0000000003.png"), cv2.IMREAD_COLOR))


def test_raw_scans_are_the_bin_files(raw_mcap: Path, realdata: Path) -> None:
    reader = DriveReader(raw_mcap)
    cloud = next(reader.clouds(LIDAR_TOPIC, [2]))
    points = np.fromfile(realdata / UDACITY / "velodyne_points" / "data" / "0000000002.bin", "<f4").reshape(-1, 4)
    np.testing.assert_array_equal(cloud.xyz, points[:, :3])
    assert cloud.stamp.frame_id == "velodyne" and cloud.dropped_points == 0


def test_raw_metadata_names_the_vehicle_and_the_source(raw_mcap: Path) -> None:
    with open(raw_mcap, "rb") as f:
        (record,) = list(make_reader(f).iter_metadata())
    assert record.name == METADATA_NAME
    assert record.metadata["vehicle"] == "kitti_car" and record.metadata["format"] == "kitti-raw"
    assert record.metadata["source"] == "kitti-raw 2011_09_26_drive_0001_sync (image_02)"
    assert record.metadata["frames"] == "0::1"


def test_raw_frames_selects_positions(raw: Path, tmp_path: Path) -> None:
    out = tmp_path / "some.mcap"
    assert run(["import", "kitti-raw", str(raw), "--out", str(out), "--frames", "1:8:3"]) == 0
    reader = DriveReader(out)
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == stamps(10)[1:8:3].tolist()
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == stamps(10, IMAGE_DELAY_NS)[1:8:3].tolist()
    assert run(["import", "kitti-raw", str(raw), "--out", str(tmp_path / "one.mcap"), "--frames", "9"]) == 0
    assert [s.stamp_ns for s in DriveReader(tmp_path / "one.mcap").stamps(LIDAR_TOPIC)] == [int(stamps(10)[9])]


def test_raw_calib_dir_where_the_calibration_lies_elsewhere(raw: Path, realdata: Path, tmp_path: Path,
                                                            capsys) -> None:
    drive = broken_copy(raw, tmp_path / "tree")
    for name in ("calib_velo_to_cam.txt", "calib_cam_to_cam.txt"):
        (drive.parent / name).unlink()
    out = tmp_path / "d.mcap"
    one_line_error(capsys, 1, ["import", "kitti-raw", str(drive), "--out", str(out)],
                   f"{drive.parent / 'calib_velo_to_cam.txt'}: missing", "--calib-dir DIR")
    assert run(["import", "kitti-raw", str(drive), "--calib-dir", str(realdata / CALIB), "--out", str(out)]) == 0
    np.testing.assert_allclose(drive_extrinsic(out)[0], KittiRawSource(raw).calibration.T_cam_lidar, atol=1e-12)


def test_raw_period_stamps_a_folder_without_timestamps(realdata: Path, tmp_path: Path) -> None:
    drive = raw_drive(realdata, tmp_path / "tree", frames=4, timestamps=False)
    out = tmp_path / "d.mcap"
    assert run(["import", "kitti-raw", str(drive), "--out", str(out), "--period", "0.1"]) == 0
    expected = [RELATIVE_ORIGIN_NS + k * 100_000_000 for k in range(4)]
    reader = DriveReader(out)
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == expected
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == expected
    # one folder with timestamps.txt: the other is stamped from its first stamp on
    from pipeline.io.kitti_files import write_raw_timestamps

    write_raw_timestamps(drive / "velodyne_points" / "timestamps.txt", stamps(4))
    assert run(["import", "kitti-raw", str(drive), "--out", str(out), "--period", "0.1", "--force"]) == 0
    reader = DriveReader(out)
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == stamps(4).tolist()
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == [int(stamps(1)[0]) + k * 100_000_000 for k in range(4)]


def test_an_imported_drive_calibrates(raw: Path, tmp_path: Path) -> None:
    drive = tmp_path / "five.mcap"
    assert run(["import", "kitti-raw", str(raw), "--out", str(drive), "--frames", "0:10:2"]) == 0
    report = tmp_path / "report.json"
    assert run(["calibrate", str(drive), "--no-chain", "--out", str(report)]) == 0
    content = json.loads(report.read_text())
    assert content["frames"]["pairs"] == 5 and content["frames"]["used"] == 5
    assert content["drive"]["lidar_frame"] == "velodyne" and content["drive"]["camera_frame"] == "camera_02_optical"
    np.testing.assert_allclose(content["initial"]["T_cam_lidar"], KittiRawSource(raw).calibration.T_cam_lidar,
                               atol=1e-12)


# ---------------------------------------------------------------------------------------------------- kitti-odometry
def test_odometry_drive_projects_like_p2_tr_and_its_tf_is_the_calibration(odometry_mcap: Path, odometry: Path,
                                                                           realdata: Path) -> None:
    P, T_rect0_velo = raw_calibration(realdata)  # P2 and Tr of the calib.txt built from the same day's files
    assert_same_pixels(odometry_mcap, P @ T_rect0_velo, 1242, 375)
    T, reader = drive_extrinsic(odometry_mcap)
    np.testing.assert_allclose(T, KittiOdometrySource(odometry).calibration.T_cam_lidar, rtol=0, atol=1e-9)
    np.testing.assert_allclose(T, kitti_calibration(odometry / "calib.txt")[1], rtol=0, atol=1e-7)
    assert reader.static_transforms()[0][:2] == ("velodyne", "camera_2_optical")


def test_odometry_stamps_are_times_txt_after_the_origin(odometry_mcap: Path, odometry: Path) -> None:
    times = [round(float(line) * 1e9) for line in (odometry / "times.txt").read_text().split()]
    reader = DriveReader(odometry_mcap)
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == [RELATIVE_ORIGIN_NS + t for t in times]
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == [RELATIVE_ORIGIN_NS + t for t in times]


def test_odometry_period_where_times_txt_is_absent(odometry: Path, tmp_path: Path) -> None:
    seq = tmp_path / "seq"
    seq.mkdir()
    for name in ("velodyne", "image_2", "calib.txt"):
        (seq / name).symlink_to(odometry / name)
    out = tmp_path / "d.mcap"
    assert run(["import", "kitti-odometry", str(seq), "--out", str(out), "--period", "0.25"]) == 0
    assert [s.stamp_ns for s in DriveReader(out).stamps(LIDAR_TOPIC)][:3] == [RELATIVE_ORIGIN_NS + k * 250_000_000
                                                                               for k in range(3)]


def test_the_commands_camera_choices_are_the_libraries() -> None:
    assert KITTI_RAW_CAMERAS == RAW_CAMERA_FOLDERS and KITTI_ODOMETRY_CAMERAS == ODOMETRY_CAMERA_FOLDERS


# ---------------------------------------------------------------------------------------------------- refused
def test_an_existing_out_is_refused_unless_force(raw: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "d.mcap"
    out.write_bytes(b"keep")
    one_line_error(capsys, 2, ["import", "kitti-raw", str(raw), "--out", str(out)], str(out), "--force")
    assert out.read_bytes() == b"keep"
    assert run(["import", "kitti-raw", str(raw), "--out", str(out), "--force", "--frames", ":2"]) == 0
    assert len(DriveReader(out).stamps(LIDAR_TOPIC)) == 2
    one_line_error(capsys, 2, ["import", "kitti-raw", str(raw), "--out", str(tmp_path)], "is a folder")
    one_line_error(capsys, 2, ["import", "kitti-raw", str(raw), "--out", str(tmp_path / "no" / "d.mcap")],
                   "does not exist")


@pytest.mark.parametrize(("frames", "expected"), [
    ("a:b", "expected START:STOP:STEP"), ("1:2:3:4", "expected START:STOP:STEP"), ("-1:", "non-negative"),
    ("::0", "STEP must be at least 1"), ("20:30", "selects no frame of the source's 10"), ("", "expected"),
])
def test_a_bad_frames_is_a_usage_error(raw: Path, tmp_path: Path, capsys, frames: str, expected: str) -> None:
    out = tmp_path / "d.mcap"
    one_line_error(capsys, 2, ["import", "kitti-raw", str(raw), "--out", str(out), f"--frames={frames}"], "--frames",
                   expected)
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("options", "expected"), [
    (["--camera", "image_04"], "Invalid value for '--camera'"),
    (["--vehicle", "../truck"], "--vehicle: the vehicle id '../truck' holds '/'"),
    (["--vehicle", ""], "--vehicle: the vehicle id is empty"),
    (["--period", "fast"], "--period fast: expected a positive time in seconds"),
    (["--period", "0"], "--period 0: expected a positive time"),
    (["--period", "0.1"], "--period: "),  # both folders have timestamps.txt
])
def test_bad_options_are_usage_errors(raw: Path, tmp_path: Path, capsys, options: list[str], expected: str) -> None:
    one_line_error(capsys, 2, ["import", "kitti-raw", str(raw), "--out", str(tmp_path / "d.mcap"), *options],
                   expected)
    assert list(tmp_path.iterdir()) == []


def test_odometry_camera_choices_and_a_missing_camera_folder(odometry: Path, tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "d.mcap")
    one_line_error(capsys, 2, ["import", "kitti-odometry", str(odometry), "--out", out, "--camera", "image_02"],
                   "Invalid value for '--camera'")
    one_line_error(capsys, 1, ["import", "kitti-odometry", str(odometry), "--out", out, "--camera", "image_3"],
                   str(odometry / "image_3"), "missing")
    one_line_error(capsys, 2, ["import", "kitti-odometry", str(odometry), "--out", out, "--period", "0.1"],
                   "times.txt gives the stamps")


def broken_copy(raw: Path, tmp_path: Path) -> Path:
    """A copy of the raw tree (links to the frames, copies of the text files) to break."""
    date = tmp_path / "2011_09_26"
    drive = date / raw.name
    for folder in ("image_02", "velodyne_points"):
        (drive / folder / "data").mkdir(parents=True)
        for file in (raw / folder / "data").iterdir():
            (drive / folder / "data" / file.name).symlink_to(file.resolve())
        (drive / folder / "timestamps.txt").write_bytes((raw / folder / "timestamps.txt").read_bytes())
    for name in ("calib_velo_to_cam.txt", "calib_cam_to_cam.txt"):
        (date / name).write_bytes((raw.parent / name).read_bytes())
    return drive


def _remove(path: Path) -> None:
    path.unlink()  # the link, or the copy: broken_copy links only the frames, which the changes below unlink first


def _write(text: str):
    def change(path: Path) -> None:
        path.unlink(missing_ok=True)
        path.write_text(text)
    return change


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.unlink()
    path.write_bytes(data[:-6])


@pytest.mark.parametrize(("target", "change", "expected"), [
    ("image_02/timestamps.txt", _remove, "missing (expected one stamp a frame; give --period SECONDS"),
    ("velodyne_points/timestamps.txt", _remove, "missing (expected one stamp a frame"),
    ("image_02/timestamps.txt", _write("2011-09-26 13:02:25.964389445\n"), "has 1 lines, but 0000000009.png needs "
                                                                          "line 10"),
    ("image_02/timestamps.txt", _write("2011-09-26 13:02:25,9\n" * 10), "line 1: expected 'YYYY-MM-DD HH:MM:SS"),
    ("image_02/timestamps.txt", _write("2011-09-26 13:02:25.1234567891\n" * 10), "line 1: expected"),
    ("image_02/timestamps.txt", _write("2011-02-30 13:02:25.5\n" * 10), "is not a date and time"),
    ("velodyne_points/timestamps.txt", _write("2011-09-26 13:02:25.5\n\n" * 5), "line 2 is empty"),
    ("../calib_velo_to_cam.txt", _remove, "missing (expected KITTI's calibration of the drive's day"),
    ("../calib_cam_to_cam.txt", _remove, "or give --calib-dir DIR"),
    ("../calib_velo_to_cam.txt", _write("R: 1 0 0 0 1 0 0 0 1\n"), "no 'T:' line"),
    ("../calib_velo_to_cam.txt", _write("R: 1 0 0 0 1 0 0 0 2\nT: 0 0 0\n"), "R and T: not a rigid transform"),
    ("../calib_cam_to_cam.txt", _write("R_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 1 2 3\n"),
     "'P_rect_02:' has 3 numbers, expected 12"),
    ("../calib_cam_to_cam.txt", _write("R_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 7 0 6 4 0 7 1 0 0 0 1 x\n"),
     "'P_rect_02:' holds"),
    ("../calib_cam_to_cam.txt", _write("R_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 0 0 0 4 0 0 0 0 0 0 0 0\n"),
     "P_rect_02: the projection's left 3x3 (K) is singular"),
    ("../calib_cam_to_cam.txt", _write("R_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 7 0 6 4 0 7 1 0 0 0 1 0\n"
                                       "S_rect_02: 1392 512\n"), "is 1242 x 375 pixels, but calib_cam_to_cam.txt"),
    ("velodyne_points/data/0000000004.bin", _truncate, "is not a multiple of 16"),
    ("image_02/data/0000000006.png", _write("not a png"), "not a PNG file"),
    ("image_02/data", lambda p: [f.unlink() for f in p.iterdir()], "no the camera's PNG frames"),
])
def test_missing_or_malformed_files_are_one_line_errors(raw: Path, tmp_path: Path, capsys, target: str, change,
                                                         expected: str) -> None:
    drive = broken_copy(raw, tmp_path / "tree")
    path = drive / target if not target.startswith("..") else drive.parent / target[3:]
    assert tmp_path in path.parents  # never resolved: a link is replaced, never the real file it points to
    change(path)
    out = tmp_path / "d.mcap"
    err = one_line_error(capsys, 1, ["import", "kitti-raw", str(drive), "--out", str(out)], expected)
    assert str(path) in err or str(path.parent) in err, err
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["tree"]  # no temporary file left either


def test_an_image_of_another_size_is_an_error_naming_it(raw: Path, tmp_path: Path, capsys) -> None:
    drive = broken_copy(raw, tmp_path / "tree")
    image = drive / "image_02" / "data" / "0000000005.png"
    image.unlink()
    cv2.imwrite(str(image), np.zeros((10, 20, 3), np.uint8))
    out = tmp_path / "d.mcap"
    one_line_error(capsys, 1, ["import", "kitti-raw", str(drive), "--out", str(out)], str(image),
                   "is 20 x 10 pixels, expected 1242 x 375")
    assert not out.exists()


def test_extract_drives_and_missing_folders_are_refused(raw: Path, tmp_path: Path, capsys) -> None:
    extract = tmp_path / "2011_09_26_drive_0001_extract"
    extract.mkdir()
    out = str(tmp_path / "d.mcap")
    one_line_error(capsys, 1, ["import", "kitti-raw", str(extract), "--out", out], "an _extract drive")
    one_line_error(capsys, 1, ["import", "kitti-raw", str(tmp_path / "nothing"), "--out", out], "not a folder")
    one_line_error(capsys, 1, ["import", "kitti-raw", str(raw), "--out", out, "--camera", "image_03"],
                   str(raw / "image_03" / "data"), "missing")
    one_line_error(capsys, 1, ["import", "kitti-odometry", str(raw), "--out", out], str(raw / "image_2"), "missing")


def test_an_interrupted_import_leaves_nothing_at_out(raw: Path, tmp_path: Path, monkeypatch) -> None:
    from pipeline.data.importers import kitti

    calls = []

    def interrupted(path: Path, stamp_ns: int):
        calls.append(path)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(path, stamp_ns)

    real = kitti._read_scan
    monkeypatch.setattr(kitti, "_read_scan", interrupted)
    out = tmp_path / "d.mcap"
    assert run(["import", "kitti-raw", str(raw), "--out", str(out)]) == 130
    assert list(tmp_path.iterdir()) == []
    out.write_bytes(b"old")  # with --force, the old file stays as it was
    calls.clear()
    assert run(["import", "kitti-raw", str(raw), "--out", str(out), "--force"]) == 130
    assert out.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["d.mcap"]
