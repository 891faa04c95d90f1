"""The chunked Zarr (v3) frame store that ingest writes and every later stage reads.

One store per ingest key: ``<workdir>/ingest/<key>/store.zarr``. ``N`` frames, ``P`` points in all, ``S`` sequences::

    images          (N, Hmax, Wmax, 3) uint8   RGB at native resolution, one frame per chunk, zstd; images smaller
                                               than the largest (KITTI sizes vary) are padded right and bottom
    image_size      (N, 2) int32               (width, height) of each frame's image before padding
    points          (P, 4) float32             x, y, z (m, LiDAR frame), intensity (the sensor's own scale)
    ring            (P,) int16                 beam index, 0 = top beam; -1 where unknown
    offsets         (N + 1,) int64             frame i's points are points[offsets[i]:offsets[i + 1]]
    image_stamp_ns  (N,) int64                 image header stamp (-1 where the dataset has none)
    scan_stamp_ns   (N,) int64                 scan stamp (-1 where unknown)
    sequence        (N,) int32                 index into sequences/*
    valid           (N,) bool                  False for frames skipped under ingest.on_error: skip
    source_image    (N,) str                   image path relative to the source root
    source_scan     (N,) str                   scan path relative to the source root
    splits/{train,val,test}  (n,) int64        frame indices of each split (valid frames only)
    sequences/name  (S,) str
    sequences/K     (S, 3, 3) float64          intrinsics, pixels
    sequences/D     (S, 5) float64             plumb_bob k1 k2 p1 p2 k3
    sequences/image_size (S, 2) int32          (width, height)
    sequences/T_cam_lidar (S, 4, 4) float64    LiDAR points into the camera optical frame (ground truth)

Attributes: ``schema_version``, ``dataset`` (kind), ``lidar``, ``source_root``, ``calibpipe_version``,
``pairing`` ("timestamp" or "index"), ``split_source``, ``frames_written`` (frames whose images and points are in
place; an interrupted ingest resumes from there) and ``complete``. The same store opens from any fsspec URL
(``s3://...``, ``memory://...``) with :func:`open_store`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import ZstdCodec

SCHEMA_VERSION = 1
POINTS_CHUNK = 1 << 18  # points per chunk of the flat arrays


def open_store(url: str | Path, mode: str = "r") -> zarr.Group:
    """Open a frame store from a local path or an fsspec URL."""
    return zarr.open_group(str(url), mode=mode)


def create_store(path: Path, n_frames: int, max_size: tuple[int, int], compression_level: int, attrs: dict) -> zarr.Group:
    """An empty store for ``n_frames`` frames with images up to ``max_size`` = (width, height)."""
    width, height = max_size
    group = zarr.open_group(str(path), mode="w")
    group.create_array("images", shape=(n_frames, height, width, 3), chunks=(1, height, width, 3), dtype="uint8",
                       compressors=ZstdCodec(level=compression_level), fill_value=0)
    group.create_array("image_size", shape=(n_frames, 2), dtype="int32", fill_value=0)
    group.create_array("points", shape=(0, 4), chunks=(POINTS_CHUNK, 4), dtype="float32", compressors=ZstdCodec(level=1))
    group.create_array("ring", shape=(0,), chunks=(POINTS_CHUNK,), dtype="int16", compressors=ZstdCodec(level=1))
    group.create_array("offsets", shape=(n_frames + 1,), dtype="int64", fill_value=0)
    for name in ("image_stamp_ns", "scan_stamp_ns"):
        group.create_array(name, shape=(n_frames,), dtype="int64", fill_value=-1)
    group.create_array("sequence", shape=(n_frames,), dtype="int32", fill_value=-1)
    group.create_array("valid", shape=(n_frames,), dtype="bool", fill_value=False)
    group.attrs.update({"schema_version": SCHEMA_VERSION, "frames_written": 0, "complete": False, **attrs})
    return group


def write_string_array(group: zarr.Group, name: str, values: list[str]) -> None:
    array = group.create_array(name, shape=(len(values),), dtype=str, overwrite=True)
    if values:
        array[:] = np.asarray(values, dtype=object)


def write_array(group: zarr.Group, name: str, values: np.ndarray) -> None:
    values = np.asarray(values)
    group.create_array(name, shape=values.shape, dtype=values.dtype, overwrite=True)
    if values.size:
        group[name][...] = values


def frame_points(group: zarr.Group, index: int) -> tuple[np.ndarray, np.ndarray]:
    """``(points (n, 4) float32, ring (n,) int16)`` of one frame."""
    start, stop = (int(v) for v in group["offsets"][index : index + 2])
    return group["points"][start:stop], group["ring"][start:stop]


def frame_image(group: zarr.Group, index: int) -> np.ndarray:
    """One frame's RGB image, (H, W, 3) uint8, padding removed."""
    width, height = (int(v) for v in group["image_size"][index])
    return group["images"][index, :height, :width]


def summary(group: zarr.Group) -> dict[str, Any]:
    """Counts for manifests and messages."""
    return {
        "frames": int(group["valid"][:].sum()),
        "points": int(group["points"].shape[0]),
        "sequences": int(group["sequences/name"].shape[0]),
        "splits": {name: int(group[f"splits/{name}"].shape[0]) for name in ("train", "val", "test")},
    }
