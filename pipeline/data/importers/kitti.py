"""KITTI as import sources (:mod:`pipeline.data.importers.source`): ``kitti-raw`` drives, ``kitti-odometry`` sequences.

Raw drive (``DRIVE_DIR``, a ``_sync`` download: synchronised and rectified)::

    DATE/calib_velo_to_cam.txt, DATE/calib_cam_to_cam.txt      or in --calib-dir DIR
    DATE/DATE_drive_NNNN_sync/image_0X/data/NNNNNNNNNN.png     X = 0, 1 (grey), 2, 3 (colour); --camera image_0X
    DATE/DATE_drive_NNNN_sync/image_0X/timestamps.txt
    DATE/DATE_drive_NNNN_sync/velodyne_points/data/NNNNNNNNNN.bin
    DATE/DATE_drive_NNNN_sync/velodyne_points/timestamps.txt

Odometry sequence (``SEQ_DIR``)::

    SEQ_DIR/velodyne/NNNNNN.bin, SEQ_DIR/image_X/NNNNNN.png (--camera image_X), SEQ_DIR/calib.txt, SEQ_DIR/times.txt

Frames: one per frame number found in the camera's or the LiDAR's ``data`` folder (a number with only one of the two
gives a frame with only that one), in ascending order; position ``k`` is the ``k``-th of them. Stamps: line ``n`` of
the folder's ``timestamps.txt`` for frame ``n`` (raw; 9 fractional digits read exactly), or line ``n`` of ``times.txt``
plus :data:`~pipeline.data.importers.source.RELATIVE_ORIGIN_NS` for both sensors (odometry). Where that file is
absent, ``period_ns`` (``--period SECONDS``) stamps frame ``n`` at ``n * period`` after the other raw folder's first
stamp, or after ``RELATIVE_ORIGIN_NS``; without it the import is refused, and so is ``--period`` where every file is
present. An ``_extract`` drive (unsynchronised, unrectified) is refused.

Calibration (:mod:`pipeline.io.kitti_files`): the rectified camera with ``K = P[:, :3]``, ``D = 0`` and the image size
of its first PNG (raw: which must equal ``S_rect_0X``); the extrinsic ``T_cam_lidar = [I | K^-1 P[:, 3]] ·
R_rect_00 · T_cam0_velo`` (raw, ``P = P_rect_0X``) or ``[I | K^-1 P[:, 3]] · Tr`` (odometry, ``P = PX``), kept as its
nearest rigid transform (KITTI prints 7 digits: a few 1e-8 off a rotation). Frame ids: ``velodyne`` and
``camera_0X_optical`` (raw) / ``camera_X_optical`` (odometry). Scans: x, y, z, reflectance as intensity, no ring.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from pipeline.data.importers.source import (
    RELATIVE_ORIGIN_NS,
    EncodedImage,
    Frame,
    ImportUsageError,
    Scan,
    SourceCalibration,
    nearest_rigid,
    scan_points,
)
from pipeline.data.kitti_odometry import kitti_calibration
from pipeline.errors import InputError
from pipeline.io.kitti_files import (
    ODOMETRY_CAMERAS,
    RAW_CAMERAS,
    png_size,
    png_size_of_bytes,
    read_calib_cam_to_cam,
    read_calib_velo_to_cam,
    read_odometry_times,
    read_raw_timestamps,
    rectified_extrinsic,
)
from pipeline.io.rellis_files import FormatError, read_bin

__all__ = ["RAW_CAMERA_FOLDERS", "ODOMETRY_CAMERA_FOLDERS", "LIDAR_FRAME", "KittiRawSource", "KittiOdometrySource"]

RAW_CAMERA_FOLDERS = tuple(f"image_{c}" for c in RAW_CAMERAS)  #: image_00 .. image_03
ODOMETRY_CAMERA_FOLDERS = tuple(f"image_{c}" for c in ODOMETRY_CAMERAS)  #: image_0 .. image_3
LIDAR_FRAME = "velodyne"
_RAW_LIDAR_FOLDER = "velodyne_points"


def _check_camera(camera: str, choices: tuple[str, ...]) -> None:
    if camera not in choices:
        raise ImportUsageError(f"--camera {camera}: expected one of {', '.join(choices)}")


def _numbered(folder: Path, suffix: str, what: str) -> dict[int, Path]:
    """``{frame number: file}`` of the digit-named ``*suffix`` files of ``folder``."""
    if not folder.is_dir():
        raise InputError(f"{folder}: missing (expected a folder of {what})")
    found = {int(p.stem): p for p in folder.iterdir() if p.suffix == suffix and p.stem.isdigit()}
    if not found:
        raise InputError(f"{folder}: no {what} (digit-named {suffix} files)")
    return found


def _stamps_of_file(path: Path, numbers: dict[int, Path], raw: bool) -> np.ndarray:
    stamps = read_raw_timestamps(path) if raw else read_odometry_times(path)
    last = max(numbers)
    if len(stamps) <= last:
        raise FormatError(path, f"has {len(stamps)} lines, but {numbers[last].name} needs line {last + 1} (expected "
                                "one stamp a frame, line n for frame n - 1)")
    return stamps


def _missing_stamps(path: Path) -> InputError:
    return InputError(f"{path}: missing (expected one stamp a frame; give --period SECONDS to stamp frames that far "
                      "apart)")


def _rigid(T: np.ndarray, path: Path, what: str) -> np.ndarray:
    try:
        return nearest_rigid(T)
    except ValueError as exc:
        raise FormatError(path, f"{what}: {exc}") from None


def _read_scan(path: Path, stamp_ns: int) -> Scan:
    return Scan(int(stamp_ns), scan_points(read_bin(path)))


def _read_image(path: Path, stamp_ns: int, size: tuple[int, int]) -> EncodedImage:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(path, f"cannot read the image ({exc.strerror})") from None
    found = png_size_of_bytes(data, path)
    if found != size:
        raise FormatError(path, f"is {found[0]} x {found[1]} pixels, expected {size[0]} x {size[1]} as the camera's "
                                "first image")
    return EncodedImage(int(stamp_ns), data, "png")


class _NumberedFrames:
    """Frames of matching frame numbers in an image and a scan folder, with a stamp array for each."""

    format: str
    description: str
    calibration: SourceCalibration

    def _set_frames(self, images: dict[int, Path], scans: dict[int, Path], image_stamps: np.ndarray,
                    scan_stamps: np.ndarray, size: tuple[int, int]) -> None:
        self._images, self._scans = images, scans
        self._image_stamps, self._scan_stamps = image_stamps, scan_stamps
        self._size = size
        self._numbers = sorted(images.keys() | scans.keys())

    def __len__(self) -> int:
        return len(self._numbers)

    def frames(self, positions: range) -> Iterator[Frame]:
        for position in positions:
            number = self._numbers[position]
            scan = self._scans.get(number)
            image = self._images.get(number)
            yield Frame(
                position,
                None if scan is None else _read_scan(scan, self._scan_stamps[number]),
                None if image is None else _read_image(image, self._image_stamps[number], self._size),
            )


class KittiRawSource(_NumberedFrames):
    """A raw ``_sync`` drive (the module docstring); ``camera`` one of :data:`RAW_CAMERA_FOLDERS`."""

    format = "kitti-raw"

    def __init__(self, drive_dir: Path, camera: str = "image_02", calib_dir: Path | None = None,
                 period_ns: int | None = None) -> None:
        _check_camera(camera, RAW_CAMERA_FOLDERS)
        drive_dir = Path(drive_dir)
        named = Path(os.path.abspath(drive_dir))  # the folders the path names (a linked drive keeps its DATE/)
        layout = f"a KITTI raw drive DATE/DATE_drive_NNNN_sync holding {camera}/ and {_RAW_LIDAR_FOLDER}/"
        if not drive_dir.is_dir():
            raise InputError(f"{drive_dir}: not a folder (expected {layout})")
        if named.name.endswith("_extract"):
            raise InputError(f"{drive_dir}: an _extract drive (unsynchronised, unrectified images) cannot be imported "
                             "(expected the DATE_drive_NNNN_sync download of it)")
        self.description = f"kitti-raw {named.name} ({camera})"
        images = _numbered(drive_dir / camera / "data", ".png", f"the camera's PNG frames ({layout})")
        scans = _numbered(drive_dir / _RAW_LIDAR_FOLDER / "data", ".bin", f"Velodyne .bin scans ({layout})")
        stamp_files = {"image": drive_dir / camera / "timestamps.txt",
                       "scan": drive_dir / _RAW_LIDAR_FOLDER / "timestamps.txt"}
        present = {kind: path.is_file() for kind, path in stamp_files.items()}
        if period_ns is not None and all(present.values()):
            raise ImportUsageError(f"--period: {stamp_files['image']} and {stamp_files['scan']} give the stamps "
                                   "(--period is for a folder without timestamps.txt)")
        read = {kind: _stamps_of_file(stamp_files[kind], numbers, raw=True)
                for kind, numbers in (("image", images), ("scan", scans)) if present[kind]}
        for kind, numbers in (("image", images), ("scan", scans)):
            if kind in read:
                continue
            if period_ns is None:
                raise _missing_stamps(stamp_files[kind])
            other = read.get("scan" if kind == "image" else "image")
            origin = int(other[0]) if other is not None and len(other) else RELATIVE_ORIGIN_NS
            read[kind] = origin + np.arange(max(numbers) + 1, dtype=np.int64) * int(period_ns)

        calib_dir = named.parent if calib_dir is None else Path(calib_dir)
        velo_to_cam, cam_to_cam = calib_dir / "calib_velo_to_cam.txt", calib_dir / "calib_cam_to_cam.txt"
        for path in (velo_to_cam, cam_to_cam):
            if not path.is_file():
                raise InputError(f"{path}: missing (expected KITTI's calibration of the drive's day in DATE/ beside "
                                 "the drive, or give --calib-dir DIR)")
        T_cam0_velo = _rigid(read_calib_velo_to_cam(velo_to_cam), velo_to_cam, "R and T")
        rect = read_calib_cam_to_cam(cam_to_cam, camera[-2:])
        R_rect_00 = np.eye(4)
        R_rect_00[:3, :3] = rect.R_rect_00
        _rigid(R_rect_00, cam_to_cam, "R_rect_00")
        try:
            T_cam_lidar = rectified_extrinsic(rect.P_rect, R_rect_00 @ T_cam0_velo)
        except ValueError as exc:
            raise FormatError(cam_to_cam, f"P_rect_{camera[-2:]}: {exc}") from None
        first = images[min(images)]
        size = png_size(first)
        if rect.size is not None and rect.size != size:
            raise FormatError(first, f"is {size[0]} x {size[1]} pixels, but {cam_to_cam.name} gives S_rect_"
                                     f"{camera[-2:]} {rect.size[0]} x {rect.size[1]} (expected the rectified images "
                                     "of a _sync drive)")
        self.calibration = SourceCalibration(LIDAR_FRAME, f"camera_{camera[-2:]}_optical", size[0], size[1],
                                             rect.P_rect[:, :3], np.zeros(5), _rigid(T_cam_lidar, cam_to_cam,
                                                                                     "the extrinsic"))
        self._set_frames(images, scans, read["image"], read["scan"], size)


class KittiOdometrySource(_NumberedFrames):
    """An odometry sequence (the module docstring); ``camera`` one of :data:`ODOMETRY_CAMERA_FOLDERS`."""

    format = "kitti-odometry"

    def __init__(self, seq_dir: Path, camera: str = "image_2", period_ns: int | None = None) -> None:
        _check_camera(camera, ODOMETRY_CAMERA_FOLDERS)
        seq_dir = Path(seq_dir)
        layout = f"a KITTI odometry sequence holding velodyne/, {camera}/, calib.txt and times.txt"
        if not seq_dir.is_dir():
            raise InputError(f"{seq_dir}: not a folder (expected {layout})")
        self.description = f"kitti-odometry {Path(os.path.abspath(seq_dir)).name} ({camera})"
        images = _numbered(seq_dir / camera, ".png", f"the camera's PNG frames ({layout})")
        scans = _numbered(seq_dir / "velodyne", ".bin", f"Velodyne .bin scans ({layout})")
        times = seq_dir / "times.txt"
        if times.is_file():
            if period_ns is not None:
                raise ImportUsageError(f"--period: {times} gives the stamps (--period is for a sequence without "
                                       "times.txt)")
            both = {**scans, **images}
            stamps = RELATIVE_ORIGIN_NS + _stamps_of_file(times, both, raw=False)
        elif period_ns is None:
            raise _missing_stamps(times)
        else:
            stamps = RELATIVE_ORIGIN_NS + np.arange(max(images.keys() | scans.keys()) + 1, dtype=np.int64) * period_ns
        calib = seq_dir / "calib.txt"
        if not calib.is_file():
            raise InputError(f"{calib}: missing (expected the sequence's P0..P3 and Tr)")
        K, T_cam_lidar = kitti_calibration(calib, int(camera[-1]))
        size = png_size(images[min(images)])
        self.calibration = SourceCalibration(LIDAR_FRAME, f"camera_{camera[-1]}_optical", size[0], size[1], K,
                                             np.zeros(5), _rigid(T_cam_lidar, calib, f"P{camera[-1]} and Tr"))
        self._set_frames(images, scans, stamps, stamps, size)
