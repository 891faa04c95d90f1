"""Write a :class:`~pipeline.data.frames.DatasetIndex` into the Zarr frame store (schema in :mod:`pipeline.data.store`).

Frames are written in blocks. In each block, joblib workers read each frame's image file, decode it once to check
that it is an image (and to learn its size; the pixels are then dropped) and read its scan; the file's bytes and the
points come back to the parent, which alone appends them to the flat ``image_bytes`` and ``points`` arrays and then
records ``frames_written``, so no two processes ever write the same chunk. The stored image is the file as read,
byte for byte, so what was checked is what is stored. A run that was interrupted reopens the store, truncates both
flat arrays to the offsets of ``frames_written`` and carries on from there, as long as the store was made for the
same frame list (its ``index_digest`` attribute) with the same schema.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from pipeline import __version__
from pipeline.core.progress import progress_bar
from pipeline.data import store
from pipeline.data.frames import SPLITS, DatasetIndex, FrameRef, read_scan
from pipeline.data.mcap_frames import read_mcap_frame
from pipeline.errors import CalibpipeError, InputError
from pipeline.io.rellis_files import FormatError

log = logging.getLogger("calibpipe")
BLOCK_FRAMES = 32  # frames per block (and per resume step)


def index_digest(index: DatasetIndex) -> str:
    """Fingerprint of the frame list a store is written for (resuming into another list starts over)."""
    h = hashlib.sha256()
    for frame in index.frames:
        where = "" if frame.mcap is None else f"|{frame.mcap}"  # frames inside a drive share its path
        h.update(f"{frame.sequence}|{frame.image_path}|{frame.scan_path}|{frame.splits}{where}\n".encode())
    return h.hexdigest()


def read_image_file(path: Path) -> tuple[np.ndarray, tuple[int, int]]:
    """``(the file's bytes as uint8, (width, height))`` of a camera image, checked by decoding it with the store's
    decoder; FormatError naming the file if it is missing, unreadable or does not decode (the messages of
    :func:`pipeline.data.frames.read_image`)."""
    if not Path(path).is_file():
        raise FormatError(path, "image file is missing")
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise FormatError(path, f"cannot read the image ({exc.strerror or exc})") from None
    image = store.decode_bgr(data) if data.size else None
    if image is None:
        raise FormatError(path, "not a decodable image (expected JPEG or PNG)")
    height, width = image.shape[:2]
    return data, (width, height)


def _read_frame(
    frame: FrameRef, max_size: tuple[int, int]
) -> tuple[np.ndarray, tuple[int, int], np.ndarray, np.ndarray] | str:
    """Worker: one frame's image bytes (checked), its size, points and rings; or the error message."""
    try:
        if frame.mcap is not None:
            data, (width, height), points, ring = read_mcap_frame(frame)
        else:
            data, (width, height) = read_image_file(frame.image_path)
            points, ring = read_scan(frame)
    except CalibpipeError as exc:
        return str(exc)
    if width > max_size[0] or height > max_size[1]:
        return (f"{frame.image_path}: image is {width}x{height}, larger than its sequence's "
                f"{max_size[0]}x{max_size[1]}")
    return data, (width, height), points, ring


def _append(array, start: int, stop: int, parts: list[np.ndarray]) -> None:
    """Resize a flat array to ``stop`` rows and write ``parts`` (concatenated) at ``start``."""
    array.resize((stop, *array.shape[1:]))
    if stop > start:
        array[start:stop] = np.concatenate(parts)


def write_store(path: Path, index: DatasetIndex, jobs: int, skip_errors: bool) -> dict:
    """Write (or resume writing) the store at ``path``; returns its summary and the frames skipped."""
    digest = index_digest(index)
    max_size = index.max_image_size or (max(s.image_size[0] for s in index.sequences),
                                         max(s.image_size[1] for s in index.sequences))
    group = _open_for_resume(path, digest)
    if group is None:
        group = store.create_store(
            path,
            len(index.frames),
            {
                "dataset": index.kind,
                "lidar": index.lidar,
                "source_root": str(index.root),
                "calibpipe_version": __version__,
                "pairing": index.pairing,
                "split_source": index.split_source,
                "index_digest": digest,
            },
        )
        _write_metadata(group, index)
    start = int(group.attrs["frames_written"])
    if start:
        log.info("ingest: resuming after %d of %d frames already written", start, len(index.frames))
    skipped = list(group.attrs.get("skipped_frames", []))
    bar = progress_bar(len(index.frames), desc="ingest")
    bar.update(start)
    offsets, image_offsets = group["offsets"], group["image_offsets"]
    with Parallel(n_jobs=jobs) as parallel:
        for block_start in range(start, len(index.frames), BLOCK_FRAMES):
            block = range(block_start, min(block_start + BLOCK_FRAMES, len(index.frames)))
            results = parallel(delayed(_read_frame)(index.frames[i], max_size) for i in block)
            kept_images, kept_points, kept_rings = [], [], []
            point_start, byte_start = int(offsets[block_start]), int(image_offsets[block_start])
            points_total, bytes_total = point_start, byte_start
            block_offsets = np.empty(len(block), dtype=np.int64)
            block_image_offsets = np.empty(len(block), dtype=np.int64)
            sizes = np.zeros((len(block), 2), dtype=np.int32)
            valid = np.zeros(len(block), dtype=bool)
            for k, result in enumerate(results):
                if isinstance(result, str):
                    if not skip_errors:
                        raise InputError(result)
                    skipped.append(result)
                else:
                    data, size, points, ring = result
                    kept_images.append(data)
                    kept_points.append(points)
                    kept_rings.append(ring)
                    bytes_total += len(data)
                    points_total += len(points)
                    sizes[k] = size
                    valid[k] = True
                block_offsets[k] = points_total
                block_image_offsets[k] = bytes_total
            _append(group["image_bytes"], byte_start, bytes_total, kept_images)
            _append(group["points"], point_start, points_total, kept_points)
            _append(group["ring"], point_start, points_total, kept_rings)
            group["image_size"][block.start : block.stop] = sizes
            group["valid"][block.start : block.stop] = valid
            offsets[block.start + 1 : block.stop + 1] = block_offsets
            image_offsets[block.start + 1 : block.stop + 1] = block_image_offsets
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
        group = store.open_store(path, mode="r+")  # InputError for another schema: start over
    except Exception:  # an unreadable leftover of a crash: start over
        return None
    if group.attrs.get("index_digest") != digest:
        return None
    written = int(group.attrs.get("frames_written", 0))
    group["points"].resize((int(group["offsets"][written]), 4))
    group["ring"].resize((int(group["offsets"][written]),))
    group["image_bytes"].resize((int(group["image_offsets"][written]),))
    return group


def _write_metadata(group, index: DatasetIndex) -> None:
    names = [s.name for s in index.sequences]
    position = {name: i for i, name in enumerate(names)}
    frames = index.frames
    group["sequence"][:] = np.array([position[f.sequence] for f in frames], dtype=np.int32)
    group["image_stamp_ns"][:] = np.array(
        [-1 if f.image_stamp_ns is None else f.image_stamp_ns for f in frames], dtype=np.int64
    )
    group["scan_stamp_ns"][:] = np.array(
        [-1 if f.scan_stamp_ns is None else f.scan_stamp_ns for f in frames], dtype=np.int64
    )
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
