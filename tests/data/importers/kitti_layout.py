"""KITTI layouts built from the real frames in ``realdata/`` (tests/conftest.py), for the importer's tests and its
benchmark.

``udacity_sfnd/`` has 10 consecutive frames of a KITTI raw drive of 2011-09-26 (image_02 PNGs, Velodyne .bin, no
timestamps) and ``python_camera_library/`` that day's calibration files (PROVENANCE.md, sections 6 and 7). The frames
are linked (``frames`` may exceed 10: frame ``k`` is the real frame ``k % 10``), and the stamps written are
:data:`FIRST_STAMP_NS` plus ``k`` periods of :data:`PERIOD_NS` (the images :data:`IMAGE_DELAY_NS` later), with odd
nanosecond digits so that a parse through float or ``%f`` would show.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from pipeline.io.kitti_files import write_raw_timestamps
from pipeline.io.rellis_files import write_calib_txt

UDACITY = Path("udacity_sfnd/images/KITTI/2011_09_26")
CALIB = Path("python_camera_library/test_data/kitti/2011_09_26_calib/2011_09_26")
DRIVE = "2011_09_26_drive_0001_sync"
FIRST_STAMP_NS = 1_317_042_145_964_389_445  # 2011-09-26 13:02:25.964389445 UTC
PERIOD_NS = 103_725_813
IMAGE_DELAY_NS = 3_123_457
REAL_FRAMES = 10


def calib_values(path: Path) -> dict[str, np.ndarray]:
    """A KITTI calibration text file's numeric lines, parsed here independently of the code under test."""
    values = {}
    for line in path.read_text().splitlines():
        key, _, rest = line.partition(":")
        try:
            values[key] = np.array(rest.split(), dtype=np.float64)
        except ValueError:
            continue  # calib_time
    return values


def raw_calibration(realdata: Path, camera: str = "02") -> tuple[np.ndarray, np.ndarray]:
    """``(P_rect_0X, R_rect_00 @ Tr_velo_to_cam as 4x4)`` from the day's text files: ``P @ T`` projects Velodyne
    points into image X."""
    cam = calib_values(realdata / CALIB / "calib_cam_to_cam.txt")
    velo = calib_values(realdata / CALIB / "calib_velo_to_cam.txt")
    Tr = np.eye(4)
    Tr[:3, :3], Tr[:3, 3] = velo["R"].reshape(3, 3), velo["T"]
    R0 = np.eye(4)
    R0[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    return cam[f"P_rect_{camera}"].reshape(3, 4), R0 @ Tr


def offset_transform(offset: np.ndarray) -> np.ndarray:
    """``[I | offset]``."""
    T = np.eye(4)
    T[:3, 3] = offset
    return T


def stamps(frames: int, delay_ns: int = 0) -> np.ndarray:
    return FIRST_STAMP_NS + delay_ns + np.arange(frames, dtype=np.int64) * PERIOD_NS


def raw_drive(realdata: Path, root: Path, frames: int = REAL_FRAMES, timestamps: bool = True) -> Path:
    """``root/2011_09_26/2011_09_26_drive_0001_sync`` with image_02 and velodyne_points (``timestamps.txt`` unless
    ``timestamps`` is off) and the day's calibration in ``root/2011_09_26``; returns the drive folder."""
    date = root / "2011_09_26"
    drive = date / DRIVE
    for folder, suffix in (("image_02", "png"), ("velodyne_points", "bin")):
        (drive / folder / "data").mkdir(parents=True)
        for k in range(frames):
            (drive / folder / "data" / f"{k:010d}.{suffix}").symlink_to(
                realdata / UDACITY / folder / "data" / f"{k % REAL_FRAMES:010d}.{suffix}")
    if timestamps:
        write_raw_timestamps(drive / "image_02" / "timestamps.txt", stamps(frames, IMAGE_DELAY_NS))
        write_raw_timestamps(drive / "velodyne_points" / "timestamps.txt", stamps(frames))
    for name in ("calib_velo_to_cam.txt", "calib_cam_to_cam.txt"):
        shutil.copy(realdata / CALIB / name, date / name)
    return drive


def odometry_sequence(realdata: Path, root: Path, frames: int = REAL_FRAMES) -> Path:
    """``root/00`` as an odometry sequence of the same frames: ``calib.txt`` with ``P0..P3 = P_rect_00..03`` and
    ``Tr = R_rect_00 @ Tr_velo_to_cam`` (odometry's Tr maps into rectified camera 0), ``times.txt`` in seconds as
    KITTI writes it (``%e``)."""
    seq = root / "00"
    for folder, source, suffix in (("image_2", "image_02", "png"), ("velodyne", "velodyne_points", "bin")):
        (seq / folder).mkdir(parents=True)
        for k in range(frames):
            (seq / folder / f"{k:06d}.{suffix}").symlink_to(
                realdata / UDACITY / source / "data" / f"{k % REAL_FRAMES:010d}.{suffix}")
    cam = calib_values(realdata / CALIB / "calib_cam_to_cam.txt")
    _, T_rect0_velo = raw_calibration(realdata)
    matrices = {f"P{i}": cam[f"P_rect_0{i}"].reshape(3, 4) for i in range(4)}
    matrices["Tr"] = T_rect0_velo[:3]
    write_calib_txt(seq / "calib.txt", matrices)
    (seq / "times.txt").write_text("".join(f"{k * 0.1036224:.6e}\n" for k in range(frames)))
    return seq
