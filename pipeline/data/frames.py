"""The frame index a dataset reader produces and ingest consumes.

A :class:`DatasetIndex` lists the sequences (each with its own calibration: ``K``, plumb_bob ``D``, the image
size and ``T_cam_lidar``, the transform mapping LiDAR points into the camera optical frame) and the frames (an
image file paired with a scan file, their timestamps in integer nanoseconds where known, and the split the frame
belongs to). Readers only look at names and small calibration files; the images and scans themselves are read
by ingest's workers through :func:`read_scan` and :func:`read_image`, which raise
:class:`~pipeline.io.rellis_files.FormatError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pipeline.io.rellis_files import FormatError, read_bin

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class SequenceCalibration:
    name: str  # sequence name as on disk, e.g. "00000"
    K: np.ndarray  # (3, 3) intrinsics of the images as stored, pixels
    D: np.ndarray  # (5,) plumb_bob k1 k2 p1 p2 k3 (zeros for rectified images)
    image_size: tuple[int, int]  # (width, height) of the images, pixels
    T_cam_lidar: np.ndarray  # (4, 4) LiDAR points into the camera optical frame, metres


@dataclass(frozen=True)
class McapFrame:
    """Where a frame of a logged drive is (``dataset.kind: mcap``): message ordinals within their topics."""

    lidar_topic: str  # the drive's PointCloud2 topic
    image_topic: str  # its camera topic
    scan: int  # ordinal of the scan on lidar_topic
    image: int  # ordinal of the paired image on image_topic


@dataclass(frozen=True)
class FrameRef:
    sequence: str  # name of its sequence
    image_path: Path  # absolute path of the camera image
    scan_path: Path  # absolute path of the LiDAR scan (.bin, float32 x y z intensity)
    image_stamp_ns: int | None  # image header stamp, ns (None where the dataset has none)
    scan_stamp_ns: int | None  # scan stamp, ns (None where unknown)
    splits: tuple[str, ...]  # the splits it belongs to (KITTI's sequence 00 is in both val and test)
    organised_beams: int = 0  # >0: the scan is organised column-major with this many beams (ring = i % beams)
    beam_elevations_deg: tuple[float, ...] = ()  # else, if given: ring = the nearest beam elevation (0 = top)
    mcap: McapFrame | None = None  # a logged drive's frame: image_path and scan_path are both the drive


@dataclass
class DatasetIndex:
    kind: str  # dataset.kind: "rellis3d", "kitti_odometry" or "mcap" (pipeline.data.sources.DATASET_KINDS)
    lidar: str  # which LiDAR the scans come from ("vel", "os1", "hdl64")
    root: Path  # the dataset root that was read
    sequences: list[SequenceCalibration]
    frames: list[FrameRef]
    pairing: str  # "timestamp" or "index"
    split_source: str  # "official lists", "seeded by sequence (seed N)", ...
    max_image_size: tuple[int, int] | None = None  # (width, height) bound of all images if they vary in a sequence
    warnings: list[str] = field(default_factory=list)  # said to the user and recorded in the manifest
    skipped: list[str] = field(default_factory=list)  # inputs skipped under ingest.on_error: skip, with why
    trusted: list[dict] = field(default_factory=list)  # mcap: each trusted file read (vehicle, file, sha256, drives)


def read_image(path: Path) -> np.ndarray:
    """A camera image as BGR uint8 (H, W, 3); FormatError naming the file if it is missing or does not decode."""
    data = np.fromfile(path, dtype=np.uint8) if Path(path).is_file() else None
    if data is None:
        raise FormatError(path, "image file is missing")
    image = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if image is None:
        raise FormatError(path, "not a decodable image (expected JPEG or PNG)")
    return image


def read_scan(frame: FrameRef) -> tuple[np.ndarray, np.ndarray]:
    """The scan's returns as ``(points (N, 4) float32 x y z intensity, ring (N,) int16)`` with no-return points
    (x = y = z = 0) dropped; ring is -1 where the dataset does not tell it."""
    points = read_bin(frame.scan_path)
    if frame.organised_beams:
        ring = (np.arange(len(points)) % frame.organised_beams).astype(np.int16)
    else:
        ring = None
    keep = np.any(points[:, :3] != 0, axis=1)
    points = points[keep]
    if ring is not None:
        return points, ring[keep]
    if frame.beam_elevations_deg:
        return points, ring_from_elevation(points[:, :3], frame.beam_elevations_deg)
    return points, np.full(len(points), -1, dtype=np.int16)


def ring_from_elevation(xyz: np.ndarray, beam_elevations_deg: tuple[float, ...]) -> np.ndarray:
    """Estimate each point's beam from its elevation in the LiDAR frame: the index of the nearest beam angle
    (beams listed top first). Exact for a sensor whose beams all fire from the origin; for real sensors, whose
    beams have small offsets, it can be off by one ring near the dense middle of the table."""
    elevation = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    table = np.asarray(beam_elevations_deg, dtype=np.float64)
    order = np.argsort(table)
    sorted_table = table[order]
    right = np.clip(np.searchsorted(sorted_table, elevation), 1, len(table) - 1)
    nearer_left = (elevation - sorted_table[right - 1]) < (sorted_table[right] - elevation)
    return order[np.where(nearer_left, right - 1, right)].astype(np.int16)
