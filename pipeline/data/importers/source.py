"""What an import format gives the common writer: the source's calibration and an iterator of its frames.

A format is one module of :mod:`pipeline.data.importers` with a class satisfying :class:`ImportSource`:

- ``format``: the command's name (``"kitti-raw"``), ``description``: one line naming what is read
  (``"kitti-raw 2011_09_26_drive_0001_sync (image_02)"``), written into the drive's metadata;
- ``calibration``: a :class:`SourceCalibration` (frame ids, the camera's intrinsics and image size, the extrinsic
  ``T_cam_lidar`` or None where the source has none);
- ``len(source)``: how many frames it has, so that ``--frames START:STOP:STEP`` (:mod:`.selection`) resolves to
  positions ``0 .. len - 1`` before anything is read;
- ``frames(positions)``: a lazy iterator of :class:`Frame` for those positions (a ``range``, ascending), reading each
  frame's files only when it is asked for, so that memory does not grow with the drive.

A source may also keep ``warnings``, a list of one-line notes (a bag's missing frame id, an option that overrides
the source's own calibration); the command prints each as ``warning: ...`` when the source is made and, for those
added while its frames are read, when the drive is written.

The source checks its own files and raises :class:`~pipeline.io.rellis_files.FormatError` /
:class:`~pipeline.errors.InputError` (exit 1, one line naming the file and what was expected) for a missing or
malformed one, and :class:`ImportUsageError` (exit 2) for an option that cannot apply (an unknown camera, ``--period``
where it means nothing). It constructs the records below, which check what the drive needs and raise ``ValueError``
otherwise (a bug of the source, not the user's error).

Conventions: metres, integer nanoseconds; ``T_a_b`` maps points of frame b into frame a, so the extrinsic
``T_cam_lidar`` maps LiDAR points into the camera's optical frame (x right, y down, z forward). Stamps are the sensors'
acquisition times and must be > 0 (ROS reads a zero stamp as "unset", and ``calibrate`` then pairs on log time):
a source whose clock starts at zero (odometry's ``times.txt``, ``--period``) adds :data:`RELATIVE_ORIGIN_NS`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pipeline.errors import CalibpipeError
from pipeline.io.image_headers import image_format_of

__all__ = [
    "RELATIVE_ORIGIN_NS",
    "RIGID_TOLERANCE",
    "IMAGE_FORMATS",
    "ImportUsageError",
    "SourceCalibration",
    "Scan",
    "EncodedImage",
    "Frame",
    "ImportSource",
    "scan_dtype",
    "scan_points",
    "nearest_rigid",
]

RELATIVE_ORIGIN_NS = 1_000_000_000  #: stamps of a clock that starts at zero are written this far after 1970
RIGID_TOLERANCE = 1e-6  #: how far from a rotation an extrinsic's 3x3 may be (|R^T R - I|), as ros2_transforms allows
IMAGE_FORMATS = ("png", "jpeg")  #: CompressedImage formats written (the bytes of the source file, unchanged)


class ImportUsageError(CalibpipeError):
    """An import option that cannot apply (a bad ``--frames``, an unknown ``--camera``, an existing ``--out``)."""

    exit_code = 2


def scan_dtype(ring: bool) -> np.dtype:
    """The points of a written scan: ``x, y, z, intensity`` float32 (metres; intensity as the source has it), then
    ``ring`` uint16 where the source has it (point_step 16 or 18, packed)."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")]
    return np.dtype(fields + [("ring", "<u2")] if ring else fields)


def scan_points(xyzi: np.ndarray, ring: np.ndarray | None = None) -> np.ndarray:
    """``(N,)`` structured points of :func:`scan_dtype` from ``(N, 4)`` x, y, z, intensity (and ``(N,)`` rings).

    A C-contiguous little-endian float32 ``(N, 4)`` without rings is viewed, not copied."""
    xyzi = np.asarray(xyzi)
    if xyzi.ndim != 2 or xyzi.shape[1] != 4:
        raise ValueError(f"scan_points: expected (N, 4) x, y, z, intensity, got {xyzi.shape}")
    if ring is None:
        return np.ascontiguousarray(xyzi, dtype="<f4").view(scan_dtype(False)).reshape(-1)
    ring = np.asarray(ring)
    if ring.shape != (len(xyzi),) or not np.issubdtype(ring.dtype, np.integer):
        raise ValueError(f"scan_points: ring must be ({len(xyzi)},) integers, got {ring.dtype} {ring.shape}")
    points = np.empty(len(xyzi), dtype=scan_dtype(True))
    for k, name in enumerate(("x", "y", "z", "intensity")):
        points[name] = xyzi[:, k]
    points["ring"] = ring
    return points


def nearest_rigid(T: np.ndarray) -> np.ndarray:
    """The rigid transform nearest ``T`` (its 3x3 replaced by the nearest rotation, by SVD; translation kept).

    A calibration printed to 7 digits (KITTI's) is a few 1e-8 off a rotation, and a ``/tf_static`` quaternion can only
    hold a rotation. Raises ``ValueError`` when ``T`` is not a finite 4x4 with last row ``0 0 0 1`` and a 3x3 within
    :data:`RIGID_TOLERANCE` of a rotation (det +1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"expected a finite 4x4 transform, got shape {T.shape}")
    R = T[:3, :3]
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if not np.allclose(T[3], [0, 0, 0, 1]) or error > RIGID_TOLERANCE or np.linalg.det(R) <= 0:
        raise ValueError(f"not a rigid transform (|R^T R - I| = {error:.2g}, det {np.linalg.det(R):.6g}, last row "
                         f"{T[3].tolist()})")
    U, _, Vt = np.linalg.svd(R)
    out = np.eye(4)
    out[:3, :3] = U @ Vt
    out[:3, 3] = T[:3, 3]
    return out


def _check_stamp(stamp_ns: int, what: str) -> None:
    if isinstance(stamp_ns, (bool, np.bool_)) or not isinstance(stamp_ns, (int, np.integer)) or stamp_ns <= 0:
        raise ValueError(f"{what}: stamp_ns must be a positive integer (ns), got {stamp_ns!r}")


@dataclass(frozen=True, eq=False)
class SourceCalibration:
    """The source's sensors: ``lidar_frame`` and ``camera_frame`` (frame ids of the clouds and of the images and
    CameraInfo), ``width`` x ``height`` (pixels, every image), ``K`` (3x3) and ``D`` (5 plumb_bob coefficients, zeros
    for a rectified image), ``T_cam_lidar`` (4x4: kept as :func:`nearest_rigid` of the source's own, which the source
    checks first to name its file in the error; or None where the source has no extrinsic: the drive then has no
    ``/tf_static``)."""

    lidar_frame: str
    camera_frame: str
    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    T_cam_lidar: np.ndarray | None

    def __post_init__(self) -> None:
        if not self.lidar_frame or not self.camera_frame or self.lidar_frame == self.camera_frame:
            raise ValueError(f"need two distinct frame ids, got {self.lidar_frame!r} and {self.camera_frame!r}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"image size must be positive, got {self.width} x {self.height}")
        K, D = np.asarray(self.K, np.float64), np.asarray(self.D, np.float64).reshape(-1)
        if K.shape != (3, 3) or not np.isfinite(K).all() or D.shape != (5,) or not np.isfinite(D).all():
            raise ValueError(f"K must be a finite 3x3 and D 5 finite plumb_bob coefficients, got {K.shape}, {D.shape}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "D", D)
        if self.T_cam_lidar is not None:
            object.__setattr__(self, "T_cam_lidar", nearest_rigid(self.T_cam_lidar))


@dataclass(frozen=True, eq=False)
class Scan:
    """One LiDAR scan: ``stamp_ns`` (> 0) and ``points``, ``(N,)`` of :func:`scan_dtype` in the LiDAR frame."""

    stamp_ns: int
    points: np.ndarray

    def __post_init__(self) -> None:
        _check_stamp(self.stamp_ns, "scan")
        points = np.asarray(self.points)
        if points.ndim != 1 or points.dtype not in (scan_dtype(False), scan_dtype(True)):
            raise ValueError(f"scan points must be (N,) of scan_dtype(), got {points.dtype} {points.shape}")


@dataclass(frozen=True, eq=False)
class EncodedImage:
    """One camera image: ``stamp_ns`` (> 0) and the source file's bytes, ``format`` ``"png"`` or ``"jpeg"``
    (:data:`IMAGE_FORMATS`), written unchanged; its size must be the calibration's."""

    stamp_ns: int
    data: bytes
    format: str

    def __post_init__(self) -> None:
        _check_stamp(self.stamp_ns, "image")
        if self.format not in IMAGE_FORMATS or image_format_of(self.data) != self.format:
            raise ValueError(f"image bytes must be {' or '.join(IMAGE_FORMATS)} and match format {self.format!r}")


@dataclass(frozen=True, eq=False)
class Frame:
    """What a source has at one position: a scan, an image, or both (KITTI: the files of one frame number)."""

    position: int
    scan: Scan | None = None
    image: EncodedImage | None = None


class ImportSource(Protocol):
    """A format's source (the module docstring)."""

    format: str
    description: str
    calibration: SourceCalibration

    def __len__(self) -> int: ...

    def frames(self, positions: range) -> Iterator[Frame]: ...
