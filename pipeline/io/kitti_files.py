"""Readers and writers for KITTI's files (raw drives and odometry sequences): the bytes on disk, one file at a time.

No directory walking and no pairing here (:mod:`pipeline.data.kitti_odometry` and :mod:`pipeline.data.importers.kitti`
do that). Every reader raises :class:`~pipeline.io.rellis_files.FormatError` (an input error, exit 1) with a one-line
message ``"<path>: <what was expected>"``. Units: metres, integer nanoseconds, pixels.

Formats
-------
``timestamps.txt`` (raw drive; one per ``image_0X/`` and ``velodyne_points/`` folder)
    one line per frame ``YYYY-MM-DD HH:MM:SS.fffffffff``, line ``i`` the stamp of ``data/<i, 10 digits>.*``. KITTI
    writes 9 fractional digits: they are read as text into integer nanoseconds (:func:`read_raw_timestamps`; a float
    or ``%f``, which stops at microseconds, would lose them). KITTI wrote local time without a zone; it is read as UTC
    (only differences between stamps matter for pairing).
``times.txt`` (odometry sequence)
    one time per frame in seconds since the sequence start (``1.036224e-01``), read exactly into integer nanoseconds
    (decimal arithmetic, rounded half to even only beyond 9 fractional digits).
``calib_velo_to_cam.txt`` (raw, in the ``DATE/`` folder)
    ``R:`` (9, row-major) and ``T:`` (3, metres): ``T_cam0_velo``, Velodyne points into the *unrectified* camera 0.
``calib_cam_to_cam.txt`` (raw)
    per camera ``XX`` in ``00..03``: ``K_XX D_XX R_XX T_XX S_XX`` (unrectified) and ``S_rect_XX`` (width height),
    ``R_rect_XX`` (3x3), ``P_rect_XX`` (3x4 projection of rectified camera 0's frame into rectified image XX).
    ``calib_time:`` holds a date and is skipped.
``calib.txt`` (odometry)
    ``P0: .. P3:`` (3x4 projections from rectified camera 0's frame) and ``Tr:`` (3x4, ``T_rect0_velo``: Velodyne
    points into rectified camera 0), read with :func:`~pipeline.io.rellis_files.read_calib_txt`.
``NNNNNN.bin`` / ``NNNNNNNNNN.bin`` (Velodyne HDL-64E scan)
    float32 little-endian rows ``x, y, z, reflectance``, 16 bytes a point, no header, no ring
    (:func:`~pipeline.io.rellis_files.read_bin`).
``*.png``
    the rectified images, 8-bit grey (cameras 0, 1) or RGB (cameras 2, 3); :func:`png_size` reads the size from the
    header.

The rectified camera's extrinsic (:func:`rectified_extrinsic`): ``P_rect_0X = K [I | K^-1 p]`` with
``K = P_rect_0X[:, :3]`` and ``p = P_rect_0X[:, 3]``, so the camera whose optical frame the image is taken in is
``T_camX_rect0 = [I | K^-1 p]``, and ``T_camX_velo = [I | K^-1 p] · R_rect_00 · T_cam0_velo`` (raw) or
``[I | K^-1 p] · Tr`` (odometry, whose ``Tr`` already maps into rectified camera 0). Projecting with ``K`` and that
extrinsic gives exactly the pixels of ``P_rect_0X · R_rect_00 · T_cam0_velo``. (``p[0] / K[0, 0]`` alone, as pykitti
takes it, ignores ``p``'s y and z terms and the principal point: 2-4 mm off.)
"""

from __future__ import annotations

import calendar
import datetime
import os
import re
from dataclasses import dataclass
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from pipeline.io.image_headers import image_format_of, image_size_of
from pipeline.io.rellis_files import FormatError, read_calib_txt

__all__ = [
    "RAW_CAMERAS",
    "ODOMETRY_CAMERAS",
    "RectifiedCamera",
    "read_raw_timestamps",
    "write_raw_timestamps",
    "read_odometry_times",
    "read_calib_velo_to_cam",
    "read_calib_cam_to_cam",
    "read_odometry_projection",
    "rectified_extrinsic",
    "png_size",
    "png_size_of_bytes",
]

PathLike = str | os.PathLike

RAW_CAMERAS = ("00", "01", "02", "03")  #: raw drive cameras (``image_0X``): grey left/right, colour left/right
ODOMETRY_CAMERAS = (0, 1, 2, 3)  #: odometry cameras (``image_X``, projection ``PX``)

_NS = 1_000_000_000
_RAW_STAMP = re.compile(r"^(\d{4})-(\d{2})-(\d{2}) (\d{2}):(\d{2}):(\d{2})(?:\.(\d{1,9}))?$")


def _read_lines(path: PathLike, what: str) -> list[str]:
    """The file's lines, trailing blank lines dropped; a blank line inside is an error."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError(path, f"missing (expected {what})") from None
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"expected a UTF-8 text file of {what} ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise FormatError(path, f"cannot read the file ({exc.strerror})") from None
    lines = [line.strip() for line in text.splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    for number, line in enumerate(lines, start=1):
        if not line:
            raise FormatError(path, f"line {number} is empty (expected {what}, one a line)")
    return lines


# ---------------------------------------------------------------------------------------------------- time stamps
def read_raw_timestamps(path: PathLike) -> np.ndarray:
    """A raw drive's ``timestamps.txt`` -> ``(n,)`` int64 nanoseconds since 1970 (UTC), line ``i`` for frame ``i``."""
    what = "'YYYY-MM-DD HH:MM:SS.fffffffff' stamps"
    stamps = []
    for number, line in enumerate(_read_lines(path, what), start=1):
        match = _RAW_STAMP.match(line)
        if match is None:
            raise FormatError(path, f"line {number}: expected 'YYYY-MM-DD HH:MM:SS.fffffffff', got {line[:40]!r}")
        year, month, day, hour, minute, second = (int(v) for v in match.groups()[:6])
        try:
            datetime.datetime(year, month, day, hour, minute, second)
        except ValueError as exc:
            raise FormatError(path, f"line {number}: {line!r} is not a date and time ({exc})") from None
        seconds = calendar.timegm((year, month, day, hour, minute, second, 0, 0, 0))
        fraction = (match.group(7) or "").ljust(9, "0")
        stamps.append(seconds * _NS + int(fraction))
    return np.array(stamps, dtype=np.int64)


def write_raw_timestamps(path: PathLike, stamps_ns: np.ndarray) -> None:
    """Write ``timestamps.txt`` as KITTI does (UTC, 9 fractional digits) from ``(n,)`` integer nanoseconds."""
    stamps = np.asarray(stamps_ns)
    if stamps.ndim != 1 or not np.issubdtype(stamps.dtype, np.integer) or (stamps.size and stamps.min() < 0):
        raise ValueError(f"write_raw_timestamps: stamps must be (n,) non-negative integers, got {stamps.dtype} "
                         f"{stamps.shape}")
    lines = []
    for stamp in stamps.tolist():
        seconds, nanoseconds = divmod(int(stamp), _NS)
        when = datetime.datetime.fromtimestamp(seconds, datetime.timezone.utc)
        lines.append(f"{when:%Y-%m-%d %H:%M:%S}.{nanoseconds:09d}\n")
    Path(path).write_text("".join(lines), encoding="utf-8")


def read_odometry_times(path: PathLike) -> np.ndarray:
    """An odometry ``times.txt`` -> ``(n,)`` int64 nanoseconds since the sequence start, exactly as written."""
    stamps = []
    for number, line in enumerate(_read_lines(path, "one time in seconds"), start=1):
        try:
            seconds = Decimal(line)
        except InvalidOperation:
            raise FormatError(path, f"line {number}: expected one time in seconds, got {line[:40]!r}") from None
        if not seconds.is_finite() or seconds < 0:
            raise FormatError(path, f"line {number}: expected a time in seconds >= 0, got {line[:40]!r}")
        stamps.append(int((seconds * _NS).to_integral_value(rounding=ROUND_HALF_EVEN)))
    return np.array(stamps, dtype=np.int64)


# ---------------------------------------------------------------------------------------------------- calibration
def _key_values(path: PathLike, what: str) -> dict[str, list[str]]:
    """``{key: tokens}`` of a ``key: value value ...`` calibration file (``calib_time`` skipped)."""
    out: dict[str, list[str]] = {}
    for number, line in enumerate(_read_lines(path, what), start=1):
        key, sep, rest = line.partition(":")
        key = key.strip()
        if not sep or not key or " " in key:
            raise FormatError(path, f"line {number}: expected 'KEY: numbers' ({what}), got {line[:60]!r}")
        if key != "calib_time":
            out[key] = rest.split()
    return out


def _matrix(path: PathLike, values: dict[str, list[str]], key: str, shape: tuple[int, ...], what: str) -> np.ndarray:
    if key not in values:
        raise FormatError(path, f"no '{key}:' line (expected {what})")
    tokens = values[key]
    size = int(np.prod(shape))
    if len(tokens) != size:
        raise FormatError(path, f"'{key}:' has {len(tokens)} numbers, expected {size} ({what})")
    try:
        numbers = np.array([float(token) for token in tokens], dtype=np.float64)
    except ValueError:
        raise FormatError(path, f"'{key}:' holds {' '.join(tokens)[:60]!r}, expected {size} numbers") from None
    if not np.isfinite(numbers).all():
        raise FormatError(path, f"'{key}:' holds a number that is not finite")
    return numbers.reshape(shape)


def read_calib_velo_to_cam(path: PathLike) -> np.ndarray:
    """``calib_velo_to_cam.txt`` -> ``T_cam0_velo`` (4x4, metres): Velodyne points into unrectified camera 0."""
    what = "R: 9 numbers and T: 3 numbers, the Velodyne to camera 0 transform"
    values = _key_values(path, what)
    T = np.eye(4)
    T[:3, :3] = _matrix(path, values, "R", (3, 3), what)
    T[:3, 3] = _matrix(path, values, "T", (3,), what)
    return T


@dataclass(frozen=True, eq=False)
class RectifiedCamera:
    """One rectified camera of ``calib_cam_to_cam.txt``: ``R_rect_00`` (3x3), ``P_rect`` (3x4, this camera's
    ``P_rect_0X``) and ``size`` (width, height from ``S_rect_0X``; None where the file has no such line)."""

    R_rect_00: np.ndarray
    P_rect: np.ndarray
    size: tuple[int, int] | None


def read_calib_cam_to_cam(path: PathLike, camera: str) -> RectifiedCamera:
    """``calib_cam_to_cam.txt`` -> the rectified camera ``camera`` (``"00"`` .. ``"03"``)."""
    if camera not in RAW_CAMERAS:
        raise ValueError(f"camera must be one of {RAW_CAMERAS}, got {camera!r}")
    what = f"R_rect_00: 9 numbers and P_rect_{camera}: 12 numbers"
    values = _key_values(path, what)
    R_rect_00 = _matrix(path, values, "R_rect_00", (3, 3), what)
    P_rect = _matrix(path, values, f"P_rect_{camera}", (3, 4), what)
    size = None
    if f"S_rect_{camera}" in values:
        width, height = _matrix(path, values, f"S_rect_{camera}", (2,), f"S_rect_{camera}: width height")
        size = (int(round(width)), int(round(height)))
    return RectifiedCamera(R_rect_00, P_rect, size)


def read_odometry_projection(path: PathLike, camera: int) -> tuple[np.ndarray, np.ndarray]:
    """Odometry ``calib.txt`` -> ``(P, T_rect0_velo)``: camera ``camera``'s 3x4 ``P<camera>`` and ``Tr`` as 4x4."""
    if camera not in ODOMETRY_CAMERAS:
        raise ValueError(f"camera must be one of {ODOMETRY_CAMERAS}, got {camera!r}")
    matrices = read_calib_txt(path)
    key = f"P{camera}"
    if key not in matrices or "Tr" not in matrices:
        raise FormatError(path, f"expected keys {key} and Tr, found {', '.join(matrices) or 'none'}")
    return matrices[key], np.vstack([matrices["Tr"], [0.0, 0.0, 0.0, 1.0]])


def rectified_extrinsic(P: np.ndarray, T_rect0_lidar: np.ndarray) -> np.ndarray:
    """``T_camX_lidar = [I | K^-1 P[:, 3]] · T_rect0_lidar`` with ``K = P[:, :3]`` (the module docstring).

    Raises ``ValueError`` when ``K`` is singular or the result is not finite."""
    P = np.asarray(P, dtype=np.float64)
    if P.shape != (3, 4):
        raise ValueError(f"P must be 3x4, got {P.shape}")
    try:
        offset = np.linalg.solve(P[:, :3], P[:, 3])
    except np.linalg.LinAlgError:
        raise ValueError("the projection's left 3x3 (K) is singular") from None
    T_camX_rect0 = np.eye(4)
    T_camX_rect0[:3, 3] = offset
    T = T_camX_rect0 @ np.asarray(T_rect0_lidar, dtype=np.float64)
    if not np.isfinite(T).all():
        raise ValueError("the extrinsic is not finite")
    return T


# ---------------------------------------------------------------------------------------------------- images
def png_size_of_bytes(data: bytes, path: PathLike) -> tuple[int, int]:
    """``(width, height)`` from the first 24 bytes of a PNG (``path`` names it in the error)."""
    size = image_size_of(data) if image_format_of(data) == "png" else None
    if size is None:
        raise FormatError(path, "not a PNG file (expected the PNG signature and an IHDR header of a non-empty image)")
    return size


def png_size(path: PathLike) -> tuple[int, int]:
    """``(width, height)`` from a PNG file's header, without decoding the image."""
    try:
        with open(path, "rb") as f:
            header = f.read(24)
    except OSError as exc:
        raise FormatError(path, f"cannot read the image ({exc.strerror})") from None
    return png_size_of_bytes(header, path)
