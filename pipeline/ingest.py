"""Write a :class:`~pipeline.datasets.frames.DatasetIndex` into the Zarr frame store (schema in :mod:`pipeline.store`).

Frames are written in blocks. In each block, joblib workers decode the images and scans and write the image chunks
straight into the store, one frame per chunk, so no two workers ever touch the same chunk; the points (a ragged,
flat array) come back to the parent, which alone appends them and then records ``frames_written``. A run that was
interrupted reopens the store, truncates the points to ``offsets[frames_written]`` and carries on from there, as
long as the store was made for the same frame list (its ``index_digest`` attribute).
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import cv2
import numpy as np
from joblib import Parallel, delayed

from pipeline import __version__, store
from pipeline.datasets.frames import SPLITS, DatasetIndex, FrameRef, read_image, read_scan
from pipeline.errors import CalibpipeError, InputError
from pipeline.progress import progress_bar

log = logging.getLogger("calibpipe")
BLOCK_FRAMES = 32  # frames per block (and per resume step)


def index_digest(index: DatasetIndex) -> str:
    """Fingerprint of the frame list a store is written for (resuming into another list starts over)."""
    h = hashlib.sha256()
    for frame in index.frames:
        h.update(f"{frame.sequence}|{frame.image_path}|{frame.scan_path}|{frame.splits}\n".encode())
    return h.hexdigest()


def _write_frame(images_path: str, position: int, frame: FrameRef) -> tuple[np.ndarray, np.ndarray, tuple[int, int]] | str:
    """Worker: decode one frame, write its image chunk; return its points, or the error message."""
    try:
        image = read_image(frame.image_path)
        points, ring = read_scan(frame)
    except CalibpipeError as exc:
        return str(exc)
    array = store.open_store(images_path, mode="r+")["images"]
    height, width = image.shape[:2]
    if height > array.shape[1] or width > array.shape[2]:
        return (f"{frame.image_path}: image is {width}x{height}, larger than its sequence's "
                f"{array.shape[2]}x{array.shape[1]}")
    padded = np.zeros(array.shape[1:], dtype=np.uint8)
    padded[:height, :width] = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    array[position] = padded
    return points, ring, (width, height)


def write_store(path: Path, index: DatasetIndex, jobs: int, compression_level: int, skip_errors: bool) -> dict:
    """Write (or resume writing) the store at ``path``; returns its summary and the frames skipped."""
    digest = index_digest(index)
    group = _open_for_resume(path, digest)
    if group is None:
        max_size = index.max_image_size or (max(s.image_size[0] for s in index.sequences),
                                             max(s.image_size[1] for s in index.sequences))
        group = store.create_store(path, len(index.frames), max_size, compression_level, {
            "dataset": index.kind, "lidar": index.lidar, "source_root": str(index.root), "calibpipe_version": __version__,
            "pairing": index.pairing, "split_source": index.split_source, "index_digest": digest,
        })
        _write_metadata(group, index)
    start = int(group.attrs["frames_written"])
    if start:
        log.info("ingest: resuming after %d of %d frames already written", start, len(index.frames))
    skipped = list(group.attrs.get("skipped_frames", []))
    bar = progress_bar(len(index.frames), desc="ingest")
    bar.update(start)
    offsets = group["offsets"]
    with Parallel(n_jobs=jobs) as parallel:
        for block_start in range(start, len(index.frames), BLOCK_FRAMES):
            block = range(block_start, min(block_start + BLOCK_FRAMES, len(index.frames)))
            results = parallel(delayed(_write_frame)(str(path), i, index.frames[i]) for i in block)
            kept_points, kept_rings = [], []
            total = int(offsets[block_start])
            block_offsets = np.empty(len(block), dtype=np.int64)
            for k, (i, result) in enumerate(zip(block, results)):
                if isinstance(result, str):
                    if not skip_errors:
                        raise InputError(result)
                    skipped.append(result)
                else:
                    points, ring, size = result
                    kept_points.append(points)
                    kept_rings.append(ring)
                    total += len(points)
                    group["image_size"][i] = size
                    group["valid"][i] = True
                block_offsets[k] = total
            start_point = int(offsets[block_start])
            group["points"].resize((total, 4))
            group["ring"].resize((total,))
            if total > start_point:
                group["points"][start_point:total] = np.concatenate(kept_points)
                group["ring"][start_point:total] = np.concatenate(kept_rings)
            offsets[block.start + 1 : block.stop + 1] = block_offsets
            group.attrs.update({"frames_written": block.stop, "skipped_frames": skipped})
            bar.update(len(block))
    bar.close()
    _write_splits(group, index)
    group.attrs["complete"] = True
    return {**store.summary(group), "skipped": skipped}


def _open_for_resume(path: Path, digest: str):
    if not (path / "zarr.json").is_file():
        return None
    try:
        group = store.open_store(path, mode="r+")
    except Exception:  # an unreadable leftover of a crash: start over
        return None
    if group.attrs.get("index_digest") != digest or group.attrs.get("schema_version") != store.SCHEMA_VERSION:
        return None
    written = int(group.attrs.get("frames_written", 0))
    total = int(group["offsets"][written])
    group["points"].resize((total, 4))
    group["ring"].resize((total,))
    return group


def _write_metadata(group, index: DatasetIndex) -> None:
    names = [s.name for s in index.sequences]
    position = {name: i for i, name in enumerate(names)}
    frames = index.frames
    group["sequence"][:] = np.array([position[f.sequence] for f in frames], dtype=np.int32)
    group["image_stamp_ns"][:] = np.array([-1 if f.image_stamp_ns is None else f.image_stamp_ns for f in frames], dtype=np.int64)
    group["scan_stamp_ns"][:] = np.array([-1 if f.scan_stamp_ns is None else f.scan_stamp_ns for f in frames], dtype=np.int64)
    store.write_string_array(group, "source_image", [str(f.image_path.relative_to(index.root)) for f in frames])
    store.write_string_array(group, "source_scan", [str(f.scan_path.relative_to(index.root)) for f in frames])
    sequences = group.require_group("sequences")
    store.write_string_array(sequences, "name", names)
    store.write_array(sequences, "K", np.stack([s.K for s in index.sequences]))
    store.write_array(sequences, "D", np.stack([s.D for s in index.sequences]))
    store.write_array(sequences, "image_size", np.array([s.image_size for s in index.sequences], dtype=np.int32))
    store.write_array(sequences, "T_cam_lidar", np.stack([s.T_cam_lidar for s in index.sequences]))


def _write_splits(group, index: DatasetIndex) -> None:
    valid = group["valid"][:]
    splits = group.require_group("splits")
    for split in SPLITS:
        members = [i for i, f in enumerate(index.frames) if split in f.splits and valid[i]]
        store.write_array(splits, split, np.array(members, dtype=np.int64))
