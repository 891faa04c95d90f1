"""A folder of LiDAR clouds and camera images paired by file name, as an import source (``calibpipe import frames``).

Layout (the CLAIM example datasets' ``pcd/`` + ``img/`` + ``gt.json``, or KITTI's ``velodyne/`` ``.bin`` scans)::

    DIR/pcd/STEM.pcd       or  DIR/velodyne/STEM.bin     clouds: one of the two folders, .pcd or .bin files in it
    DIR/img/STEM.png       or  DIR/image/STEM.jpg        images: one of the two folders, .png, .jpg or .jpeg
    --calib FILE                                         the extrinsic and the camera (pipeline.io.claim_calibration)

- Clouds: ``.pcd`` read by :func:`~pipeline.io.pcd.read_pcd` (ascii, binary or binary_compressed; x, y, z, the
  intensity field as it is stored, ``ring`` where the file has one; NaN rows dropped; only the identity VIEWPOINT),
  ``.bin`` as KITTI's float32 x, y, z, reflectance (reflectance as intensity, no ring). Metres, the LiDAR frame.
- Images: the file's bytes, unchanged (png or jpeg, recognised by their signature, not the suffix); every image must
  have the first image's size (read from the header, not decoded).
- Suffixes are matched without case; other files (and names starting with ``.``) are ignored. Both folders of one
  kind present (``pcd/`` and ``velodyne/``, or ``img/`` and ``image/``) is refused as ambiguous, and so is one stem
  twice in a folder (``a.pcd`` and ``a.bin``).
- Pairing: frame = one stem that has both a cloud and an image; a stem with only one of the two is refused (the error
  names it and counts the others), so that a folder missing a file is not calibrated on silently. Frames go in the
  natural order of their stems (digit runs compared as numbers: ``9`` before ``10``); ``--frames`` counts in it.
- Stamps (integer nanoseconds, the scan and the image of a frame stamped alike): ``period_ns`` (``--period SECONDS``)
  puts frame ``k`` at ``k * period`` after :data:`~pipeline.data.importers.source.RELATIVE_ORIGIN_NS`; or a stamps
  file (``--stamps FILE``), **one time in seconds a line, line k for frame k** in that order (the form of KITTI
  odometry's ``times.txt``: seconds from the recording's start, read exactly as text, e.g. ``0.103726``), increasing,
  as many lines as frames, written after ``RELATIVE_ORIGIN_NS`` too. One of the two is required, not both.
- Calibration (:func:`~pipeline.io.claim_calibration.read_calib_file`, with the first image's size): a CLAIM
  ``gt.json`` (its rotation quaternion is **w, x, y, z**, scalar first) or one file of calibpipe's ``--initial`` and
  ``--intrinsics`` keys side by side; ``T_cam_lidar`` maps LiDAR points into the camera optical frame.
- Frame ids :data:`LIDAR_FRAME` and :data:`CAMERA_FRAME`.
"""

from __future__ import annotations

import os
import re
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
    scan_points,
)
from pipeline.errors import InputError
from pipeline.io.claim_calibration import CalibFileError, read_calib_file
from pipeline.io.image_headers import image_format_of, image_size_of
from pipeline.io.kitti_files import read_odometry_times
from pipeline.io.pcd import read_pcd
from pipeline.io.rellis_files import FormatError, read_bin

__all__ = ["CLOUD_FOLDERS", "IMAGE_FOLDERS", "CLOUD_SUFFIXES", "IMAGE_SUFFIXES", "LIDAR_FRAME", "CAMERA_FRAME",
           "FramesSource", "natural_key"]

CLOUD_FOLDERS = ("pcd", "velodyne")
IMAGE_FOLDERS = ("img", "image")
CLOUD_SUFFIXES = (".pcd", ".bin")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
LIDAR_FRAME = "lidar"
CAMERA_FRAME = "camera_optical"
_LISTED = 3  # stems named in the error for unpaired ones


def natural_key(stem: str) -> tuple[list, str]:
    """Sort key of a file stem: digit runs as numbers (``frame9`` before ``frame10``), the stem itself on a tie
    (``01`` and ``1``)."""
    parts = re.split(r"(\d+)", stem)  # text at even places, digits at odd ones: no text is compared with a number
    return [int(part) if k % 2 else part for k, part in enumerate(parts)], stem


def _folder(root: Path, names: tuple[str, ...], what: str) -> Path:
    """The one folder of ``names`` under ``root``."""
    found = [root / name for name in names if (root / name).is_dir()]
    if len(found) > 1:
        raise InputError(f"{root}: holds both {found[0].name}/ and {found[1].name}/ (expected one folder of {what}; "
                         "move the other away)")
    if not found:
        raise InputError(f"{root}: no {' or '.join(name + '/' for name in names)} folder (expected {what})")
    return found[0]


def _files(folder: Path, suffixes: tuple[str, ...], what: str) -> dict[str, Path]:
    """``{stem: file}`` of the files of ``folder`` with one of ``suffixes`` (any case)."""
    found: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or path.suffix.lower() not in suffixes or path.is_dir():
            continue
        if path.stem in found:
            raise InputError(f"{path}: {found[path.stem].name} has the same name (expected one file a stem)")
        found[path.stem] = path
    if not found:
        raise InputError(f"{folder}: no {what} ({', '.join(suffixes)} files)")
    return found


def _paired(clouds: dict[str, Path], images: dict[str, Path], cloud_dir: Path, image_dir: Path) -> list[str]:
    """The stems with both files, in natural order; a stem with only one of them is refused."""
    lonely = sorted(clouds.keys() ^ images.keys(), key=natural_key)
    if lonely:
        stem = lonely[0]
        path, other = (clouds[stem], image_dir) if stem in clouds else (images[stem], cloud_dir)
        others = ", ".join(lonely[1:_LISTED + 1]) + (", ..." if len(lonely) > _LISTED + 1 else "")
        more = f"; {len(lonely) - 1} other stem(s) have only one side too: {others}" if others else ""
        raise InputError(f"{path}: no file of stem {stem!r} in {other}/ (expected each cloud and image paired by file "
                         f"name{more})")
    return sorted(clouds, key=natural_key)


def _stamps(count: int, period_ns: int | None, stamps_file: Path | None) -> np.ndarray:
    """``(count,)`` int64 stamps of the frames (the module docstring)."""
    if stamps_file is None:
        return RELATIVE_ORIGIN_NS + np.arange(count, dtype=np.int64) * int(period_ns)
    times = read_odometry_times(stamps_file)
    if len(times) != count:
        raise FormatError(stamps_file, f"has {len(times)} times, expected {count} (one time in seconds a line, line k "
                                       "for frame k in the stems' order)")
    steps = np.flatnonzero(np.diff(times) <= 0)
    if steps.size:
        line = int(steps[0]) + 2
        raise FormatError(stamps_file, f"line {line}: {times[line - 1] / 1e9:.9f} s is not after line {line - 1}'s "
                                       f"{times[line - 2] / 1e9:.9f} s (expected increasing times)")
    return RELATIVE_ORIGIN_NS + times


def _read_scan(path: Path, stamp_ns: int) -> Scan:
    if path.suffix.lower() == ".bin":
        return Scan(int(stamp_ns), scan_points(read_bin(path)))
    cloud = read_pcd(path)
    ring = cloud.ring
    if ring is not None and ring.size and int(ring.min()) < 0:
        raise FormatError(path, f"field 'ring' holds {int(ring.min())} (expected beam numbers from 0)")
    xyzi = np.column_stack([cloud.points, cloud.intensity])
    return Scan(int(stamp_ns), scan_points(xyzi, None if ring is None else ring.astype(np.uint16)))


def _image_bytes(path: Path) -> tuple[bytes, str, tuple[int, int]]:
    """The file's bytes, its format and size; :class:`FormatError` for anything but a readable png or jpeg."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(path, f"cannot read the image ({exc.strerror})") from None
    kind, size = image_format_of(data), image_size_of(data)
    if kind is None or size is None:
        raise FormatError(path, "not a PNG or JPEG file (expected the PNG signature and IHDR, or a JPEG frame header)")
    return data, kind, size


def _read_image(path: Path, stamp_ns: int, size: tuple[int, int]) -> EncodedImage:
    data, kind, found = _image_bytes(path)
    if found != size:
        raise FormatError(path, f"is {found[0]} x {found[1]} pixels, expected {size[0]} x {size[1]} as the first "
                                "image")
    return EncodedImage(int(stamp_ns), data, kind)


def _check_stamp_options(period_ns: int | None, stamps_file: Path | None) -> None:
    if period_ns is not None and stamps_file is not None:
        raise ImportUsageError("--period and --stamps: give one of them (--period SECONDS stamps frames that far "
                               "apart, --stamps FILE gives one time a line)")
    if period_ns is None and stamps_file is None:
        raise ImportUsageError("--period SECONDS or --stamps FILE is needed (the frames' files carry no stamps)")


class FramesSource:
    """A folder of paired clouds and images (the module docstring); ``calib`` the ``--calib`` file, ``period_ns`` or
    ``stamps_file`` (exactly one) the stamps."""

    format = "frames"

    def __init__(self, root: Path, calib: Path, period_ns: int | None = None,
                 stamps_file: Path | None = None) -> None:
        _check_stamp_options(period_ns, stamps_file)
        root = Path(root)
        layout = (f"a folder holding {' or '.join(f + '/' for f in CLOUD_FOLDERS)} and "
                  f"{' or '.join(f + '/' for f in IMAGE_FOLDERS)}, files paired by name")
        if not root.is_dir():
            raise InputError(f"{root}: not a folder (expected {layout})")
        cloud_dir = _folder(root, CLOUD_FOLDERS, "LiDAR clouds, .pcd or .bin")
        image_dir = _folder(root, IMAGE_FOLDERS, "camera images, .png or .jpg")
        clouds = _files(cloud_dir, CLOUD_SUFFIXES, "clouds")
        images = _files(image_dir, IMAGE_SUFFIXES, "images")
        self._stems = _paired(clouds, images, cloud_dir, image_dir)
        self._clouds, self._images = clouds, images
        self._stamps = _stamps(len(self._stems), period_ns, None if stamps_file is None else Path(stamps_file))
        self._size = _image_bytes(images[self._stems[0]])[2]
        self.description = (f"frames {Path(os.path.abspath(root)).name} ({cloud_dir.name}/, {image_dir.name}/, "
                            f"{len(self._stems)} frames)")
        calib_file = read_calib_file(calib, *self._size)
        try:
            self.calibration = SourceCalibration(LIDAR_FRAME, CAMERA_FRAME, self._size[0], self._size[1],
                                                 calib_file.camera.K, calib_file.camera.D, calib_file.T_cam_lidar)
        except ValueError as exc:  # read_calib_file checked both; a tolerance at the edge
            raise CalibFileError(f"--calib {calib}: {exc}") from None

    def __len__(self) -> int:
        return len(self._stems)

    def frames(self, positions: range) -> Iterator[Frame]:
        for position in positions:
            stem = self._stems[position]
            stamp = int(self._stamps[position])
            yield Frame(position, _read_scan(self._clouds[stem], stamp),
                        _read_image(self._images[stem], stamp, self._size))
