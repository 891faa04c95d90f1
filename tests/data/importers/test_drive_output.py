"""The common writer of every import format (pipeline/data/importers/drive_output.py) on a small made-up source: the
topics and frame ids, rings and jpeg, a source without an extrinsic, lazy reading, the output rules."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.config import FleetConfig
from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform
from pipeline.data.importers.drive_output import (
    CAMERA_INFO_TOPIC,
    IMAGE_TOPIC,
    LIDAR_TOPIC,
    TF_TOPIC,
    check_output,
    write_drive,
)
from pipeline.data.importers.selection import parse_frames
from pipeline.data.importers.source import (
    EncodedImage,
    Frame,
    ImportUsageError,
    Scan,
    SourceCalibration,
    nearest_rigid,
    scan_dtype,
    scan_points,
)
from pipeline.data.vehicles import vehicle_of
from pipeline.io.image_headers import image_format_of
from pipeline.io.mcap_reader import DriveReader
from pipeline.io.tf_tree import lookup

T0 = 1_700_000_000_000_000_000
K = np.array([[200.0, 0, 80], [0, 200, 60], [0, 0, 1]])
T_CAM_LIDAR = make_transform(euler_xyz_to_matrix(-1.5, 0.02, -1.6), [0.05, -0.1, 0.2])


class MadeUp:
    """A source of ``count`` frames: a 50-point scan with rings, a jpeg (every third frame: no image)."""

    format = "made-up"
    description = "made-up test source"

    def __init__(self, count: int, extrinsic: bool = True) -> None:
        self.count = count
        self.read: list[int] = []
        self.calibration = SourceCalibration("lidar_link", "cam_optical", 160, 120, K, np.zeros(5),
                                             T_CAM_LIDAR if extrinsic else None)

    def __len__(self) -> int:
        return self.count

    def frames(self, positions: range) -> Iterator[Frame]:
        for position in positions:
            self.read.append(position)
            rng = np.random.default_rng(position)
            points = scan_points(rng.uniform(-5, 5, (50, 4)).astype(np.float32), np.arange(50) % 16)
            ok, jpeg = cv2.imencode(".jpg", rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))
            image = None if position % 3 == 2 else EncodedImage(T0 + position * 100_000_000 + 5, jpeg.tobytes(),
                                                                 "jpeg")
            yield Frame(position, Scan(T0 + position * 100_000_000, points), image)


def test_a_source_becomes_a_drive_with_rings_jpeg_and_its_extrinsic(tmp_path: Path) -> None:
    source = MadeUp(6)
    summary = write_drive(source, tmp_path / "d.mcap", vehicle="truck_07")
    assert (summary.scans, summary.images, summary.start_ns) == (6, 4, T0)
    reader = DriveReader(tmp_path / "d.mcap")
    assert {(t.topic, t.count) for t in reader.inventory.topics} == {
        (TF_TOPIC, 1), (LIDAR_TOPIC, 6), (IMAGE_TOPIC, 4), (CAMERA_INFO_TOPIC, 4)}
    (edge,) = reader.static_transforms()
    assert edge[:2] == ("lidar_link", "cam_optical")
    np.testing.assert_allclose(edge[2], invert_transform(T_CAM_LIDAR), atol=1e-12)
    np.testing.assert_allclose(lookup([edge], "cam_optical", "lidar_link"), T_CAM_LIDAR, atol=1e-12)
    info = reader.camera_info(CAMERA_INFO_TOPIC)
    assert (info.width, info.height, info.frame_id) == (160, 120, "cam_optical")
    np.testing.assert_array_equal(info.K, K)
    with open(tmp_path / "d.mcap", "rb") as f:
        decoded = make_reader(f, decoder_factories=[DecoderFactory()])
        cloud = next(decoded.iter_decoded_messages(topics=[LIDAR_TOPIC]))[3]
    assert [field.name for field in cloud.fields] == ["x", "y", "z", "intensity", "ring"] and cloud.point_step == 18
    assert next(reader.images(IMAGE_TOPIC, [1])).bgr.shape == (120, 160, 3)  # jpeg decodes too
    assert vehicle_of(tmp_path / "d.mcap", LIDAR_TOPIC, FleetConfig(vehicle_from="metadata")) == "truck_07"
    assert reader.last_static_log_time_ns() == T0


def test_a_source_without_an_extrinsic_writes_no_tf(tmp_path: Path) -> None:
    write_drive(MadeUp(2, extrinsic=False), tmp_path / "d.mcap")
    assert TF_TOPIC not in {t.topic for t in DriveReader(tmp_path / "d.mcap").inventory.topics}


def test_frames_are_read_lazily_and_only_those_selected(tmp_path: Path) -> None:
    source = MadeUp(1000)
    write_drive(source, tmp_path / "d.mcap", parse_frames("10:40:10"))
    assert source.read == [10, 20, 30]
    assert [s.stamp_ns for s in DriveReader(tmp_path / "d.mcap").stamps(LIDAR_TOPIC)] == [
        T0 + k * 100_000_000 for k in (10, 20, 30)]


def test_an_error_in_the_source_leaves_nothing(tmp_path: Path) -> None:
    class Failing(MadeUp):
        def frames(self, positions: range) -> Iterator[Frame]:
            for frame in super().frames(positions):
                if frame.position == 3:
                    raise OSError("disk gone")
                yield frame

    with pytest.raises(OSError, match="disk gone"):
        write_drive(Failing(6), tmp_path / "d.mcap")
    assert list(tmp_path.iterdir()) == []


def test_output_rules(tmp_path: Path) -> None:
    (tmp_path / "x.mcap").write_bytes(b"")
    with pytest.raises(ImportUsageError, match=r"x\.mcap: exists \(pass --force to replace it\)"):
        check_output(tmp_path / "x.mcap", force=False)
    assert check_output(tmp_path / "x.mcap", force=True) == tmp_path / "x.mcap"
    with pytest.raises(ImportUsageError, match="is a folder"):
        check_output(tmp_path, force=True)
    with pytest.raises(ImportUsageError) as info:
        write_drive(MadeUp(2), tmp_path / "y.mcap", vehicle="a/b")
    assert info.value.exit_code == 2 and "holds '/'" in str(info.value)
    with pytest.raises(ImportUsageError, match=r"--frames 5::1: selects no frame of the source's 2"):
        write_drive(MadeUp(2), tmp_path / "y.mcap", parse_frames("5:"))
    assert not (tmp_path / "y.mcap").exists()


def test_records_check_what_the_drive_needs() -> None:
    assert scan_dtype(False).itemsize == 16 and scan_dtype(True).itemsize == 18
    xyzi = np.arange(8, dtype=np.float32).reshape(2, 4)
    assert np.shares_memory(scan_points(xyzi), xyzi)  # a .bin's array is viewed, not copied
    with pytest.raises(ValueError, match="stamp_ns must be a positive integer"):
        Scan(0, scan_points(xyzi))
    with pytest.raises(ValueError, match="scan_dtype"):
        Scan(1, np.zeros(3, [("x", "<f4")]))
    with pytest.raises(ValueError, match="match format 'png'"):
        EncodedImage(1, b"\xff\xd8\xff\xe0", "png")
    assert image_format_of(b"\x89PNG\r\n\x1a\nrest") == "png" and image_format_of(b"GIF89a") is None
    with pytest.raises(ValueError, match="two distinct frame ids"):
        SourceCalibration("a", "a", 1, 1, K, np.zeros(5), None)
    with pytest.raises(ValueError, match="D 5 finite plumb_bob"):
        SourceCalibration("a", "b", 1, 1, K, np.zeros(4), None)


def test_nearest_rigid_mends_printed_digits_and_refuses_the_rest() -> None:
    T = T_CAM_LIDAR.copy()
    T[:3, :3] += 3e-8 * np.array([[1, -2, 0.5], [0.3, 1, -1], [2, 0, -0.4]])
    mended = nearest_rigid(T)
    np.testing.assert_allclose(mended[:3, :3] @ mended[:3, :3].T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(mended, T, atol=1e-7)
    assert np.array_equal(mended[:3, 3], T[:3, 3])
    skewed = T_CAM_LIDAR.copy()
    skewed[0, 0] += 1e-3
    with pytest.raises(ValueError, match="not a rigid transform"):
        nearest_rigid(skewed)
    with pytest.raises(ValueError, match="not a rigid transform"):
        nearest_rigid(np.diag([1.0, 1.0, -1.0, 1.0]))  # a reflection
