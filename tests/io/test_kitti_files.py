"""KITTI's files (pipeline/io/kitti_files.py): stamps to the nanosecond, the calibration files (the real ones of
2011-09-26 where present), the rectified extrinsic's exact offset, PNG sizes, and one-line errors naming the file."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.data.kitti_odometry import kitti_calibration
from pipeline.io import kitti_files as kf
from pipeline.io.rellis_files import FormatError, write_calib_txt

CALIB = Path("python_camera_library/test_data/kitti/2011_09_26_calib/2011_09_26")


def test_raw_timestamps_keep_all_nine_digits(tmp_path: Path) -> None:
    path = tmp_path / "timestamps.txt"
    path.write_text("2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.068000001\n2011-09-26 13:02:26.1\n\n")
    stamps = kf.read_raw_timestamps(path)
    assert stamps.dtype == np.int64
    assert stamps.tolist() == [1317042145_964389445, 1317042146_068000001, 1317042146_100000000]
    assert int(np.float64(1317042145.964389445) * 1e9) != stamps[0]  # what a float would have made of it


def test_raw_timestamps_round_trip(tmp_path: Path) -> None:
    stamps = np.array([1317042145_964389445, 1317042146_000000007, 0], np.int64)
    kf.write_raw_timestamps(tmp_path / "t.txt", stamps)
    assert (tmp_path / "t.txt").read_text().splitlines()[1] == "2011-09-26 13:02:26.000000007"
    np.testing.assert_array_equal(kf.read_raw_timestamps(tmp_path / "t.txt"), stamps)
    with pytest.raises(ValueError, match="non-negative integers"):
        kf.write_raw_timestamps(tmp_path / "t.txt", np.array([1.5]))


@pytest.mark.parametrize(("text", "expected"), [
    ("2011-09-26 13:02:25.964389445x\n", "line 1: expected 'YYYY-MM-DD HH:MM:SS.fffffffff'"),
    ("2011-09-26 13:02:25.9643894451\n", "line 1: expected"),  # 10 digits
    ("2011-09-26T13:02:25.5\n", "line 1: expected"),
    ("2011-09-26 13:02:25.5\n2011-13-26 13:02:25.5\n", "line 2: '2011-13-26 13:02:25.5' is not a date and time"),
    ("2011-09-26 13:02:25.5\n\n2011-09-26 13:02:25.6\n", "line 2 is empty"),
    (b"\xff\xfe", "expected a UTF-8 text file"),
])
def test_malformed_raw_timestamps_name_the_file_and_line(tmp_path: Path, text, expected: str) -> None:
    path = tmp_path / "timestamps.txt"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(FormatError) as info:
        kf.read_raw_timestamps(path)
    assert str(info.value).startswith(f"{path}: ") and expected in str(info.value) and "\n" not in str(info.value)


def test_a_missing_stamp_file_is_a_format_error(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match=r"times\.txt: missing \(expected one time in seconds\)"):
        kf.read_odometry_times(tmp_path / "times.txt")


def test_odometry_times_are_exact_decimal_nanoseconds(tmp_path: Path) -> None:
    path = tmp_path / "times.txt"
    path.write_text("0.000000e+00\n1.036224e-01\n4541.1234567891\n12\n")
    assert kf.read_odometry_times(path).tolist() == [0, 103_622_400, 4541_123456789, 12_000_000_000]
    path.write_text("0.1\n-0.2\n")
    with pytest.raises(FormatError, match=r"line 2: expected a time in seconds >= 0"):
        kf.read_odometry_times(path)
    path.write_text("0.1\nnan\n")
    with pytest.raises(FormatError, match=r"line 2: expected a time in seconds >= 0"):
        kf.read_odometry_times(path)
    path.write_text("0.1 0.2\n")
    with pytest.raises(FormatError, match=r"line 1: expected one time in seconds, got '0.1 0.2'"):
        kf.read_odometry_times(path)


def test_real_calibration_files_of_2011_09_26(realdata: Path) -> None:
    T = kf.read_calib_velo_to_cam(realdata / CALIB / "calib_velo_to_cam.txt")
    assert T[0, 0] == 7.533745e-03 and T[2, 3] == -2.717806e-01 and T[3].tolist() == [0, 0, 0, 1]
    rect = kf.read_calib_cam_to_cam(realdata / CALIB / "calib_cam_to_cam.txt", "02")
    assert rect.size == (1242, 375) and rect.P_rect[0, 3] == 4.485728e01 and rect.R_rect_00[0, 1] == 9.837760e-03
    assert kf.read_calib_cam_to_cam(realdata / CALIB / "calib_cam_to_cam.txt", "01").P_rect[0, 3] == -3.875744e02


def test_calibration_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "calib_velo_to_cam.txt"
    path.write_text("calib_time: 15-Mar-2012 11:37:16\nR: 1 0 0 0 1 0 0 0 1\nT 0 0 0\n")
    with pytest.raises(FormatError, match=r"calib_velo_to_cam\.txt: line 3: expected 'KEY: numbers'"):
        kf.read_calib_velo_to_cam(path)
    path.write_text("R: 1 0 0 0 1 0 0 0 1\nT: 0 0 inf\n")
    with pytest.raises(FormatError, match=r"'T:' holds a number that is not finite"):
        kf.read_calib_velo_to_cam(path)
    cam = tmp_path / "calib_cam_to_cam.txt"
    cam.write_text("R_rect_00: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(FormatError, match=r"no 'P_rect_03:' line \(expected R_rect_00: 9 numbers and P_rect_03: 12"):
        kf.read_calib_cam_to_cam(cam, "03")
    with pytest.raises(ValueError, match="camera must be one of"):
        kf.read_calib_cam_to_cam(cam, "04")


def test_the_rectified_extrinsic_reproduces_the_projection_exactly(rng: np.random.Generator) -> None:
    P = np.array([[721.5377, 0, 609.5593, 44.85728], [0, 721.5377, 172.854, 0.2163791], [0, 0, 1, 0.002745884]])
    T_rect0 = np.eye(4)
    T_rect0[:3, 3] = [0.27, -0.08, -0.01]
    T = kf.rectified_extrinsic(P, T_rect0)
    points = np.hstack([rng.uniform(-20, 20, (100, 2)), rng.uniform(2, 80, (100, 1)), np.ones((100, 1))])
    expected = points @ (P @ T_rect0).T
    got = (points @ T.T)[:, :3] @ P[:, :3].T
    np.testing.assert_allclose(got[:, :2] / got[:, 2:], expected[:, :2] / expected[:, 2:], rtol=0, atol=1e-9)
    assert abs(T[0, 3] - T_rect0[0, 3] - P[0, 3] / P[0, 0]) > 2e-3  # x baseline alone: millimetres off
    with pytest.raises(ValueError, match="singular"):
        kf.rectified_extrinsic(np.zeros((3, 4)), np.eye(4))


def test_odometry_calibration_is_p_and_tr_with_the_exact_offset(tmp_path: Path) -> None:
    P2 = np.array([[718.856, 0, 607.1928, 45.38225], [0, 718.856, 185.2157, -0.1130887], [0, 0, 1, 0.003779761]])
    Tr = np.array([[0.0, -1, 0, 0.01], [0, 0, -1, -0.07], [1, 0, 0, -0.27]])
    write_calib_txt(tmp_path / "calib.txt", {"P0": np.eye(3, 4), "P1": np.eye(3, 4), "P2": P2, "P3": P2, "Tr": Tr})
    K, T = kitti_calibration(tmp_path / "calib.txt")
    np.testing.assert_array_equal(K, P2[:, :3])
    np.testing.assert_allclose(K @ T[:3], P2 @ np.vstack([Tr, [0, 0, 0, 1]]), rtol=0, atol=1e-12)
    P, Tr4 = kf.read_odometry_projection(tmp_path / "calib.txt", 0)
    np.testing.assert_array_equal(P, np.eye(3, 4))
    np.testing.assert_array_equal(Tr4[:3], Tr)
    write_calib_txt(tmp_path / "calib.txt", {"P0": np.eye(3, 4), "Tr": Tr})
    with pytest.raises(FormatError, match=r"calib\.txt: expected keys P2 and Tr, found P0, Tr"):
        kitti_calibration(tmp_path / "calib.txt")


def test_png_size_from_the_header(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((7, 13), np.uint8))
    assert kf.png_size(tmp_path / "a.png") == (13, 7)
    (tmp_path / "b.png").write_bytes(b"\xff\xd8\xff" + bytes(30))
    with pytest.raises(FormatError, match=r"b\.png: not a PNG file"):
        kf.png_size(tmp_path / "b.png")
    with pytest.raises(FormatError, match=r"c\.png: cannot read the image"):
        kf.png_size(tmp_path / "c.png")
