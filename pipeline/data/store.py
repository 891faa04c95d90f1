"""The chunked Zarr (v3) frame store that ingest writes and every later stage reads.

One store per ingest key: ``<workdir>/ingest/<key>/store.zarr``. ``N`` frames, ``P`` points in all, ``S`` sequences::

    image_bytes     (B,) uint8                 the source image files (JPEG or PNG) exactly as on disk, concatenated;
                                               uncompressed (already compressed), chunks of IMAGE_BYTES_CHUNK bytes
    image_offsets   (N + 1,) int64             frame i's file is image_bytes[image_offsets[i]:image_offsets[i + 1]]
    image_size      (N, 2) int32               (width, height) of each frame's decoded image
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

Skipped frames (``valid`` False) hold no image bytes and no points (their two offsets are equal).

Images are kept as their source files' bytes, not as decoded pixels: writing the decoded 1920x1200 RGB as a zstd
chunk (schema 1) cost ingest 3-4x the decode time and 5.4 MB a frame, while the source bytes are copied as they are
(1.2 MB for a RELLIS-3D JPEG; already compressed, so stored uncompressed). :func:`frame_image` decodes them
(``cv2.imdecode``, ``IMREAD_COLOR``, then BGR to RGB) exactly as ingest decodes every image once to check it, so it
returns what schema 1 stored as pixels. Another OpenCV / libjpeg-turbo build may decode a JPEG slightly differently;
``image_decoder`` records the build that checked the images.

Attributes: ``schema_version`` (2; schema 1 held decoded pixels in ``images`` and is refused by :func:`open_store`),
``dataset`` (kind), ``lidar``, ``source_root``, ``calibpipe_version``, ``image_decoder``, ``pairing``
("timestamp" or "index"), ``split_source``, ``frames_written`` (frames whose images and points are in place; an
interrupted ingest resumes from there) and ``complete``. The same store opens from any fsspec URL (``s3://...``,
``memory://...``) with :func:`open_store`.

Every chunk carries a checksum: zstd's content checksum (a 32-bit xxhash of the decoded chunk, :func:`checked_zstd`)
where the chunk is compressed, a crc32c after the chunk (:data:`CHECKED_RAW`) for the uncompressed image bytes. A chunk
damaged after it was written (a flipped byte, a truncated file) so fails to decode instead of reading as other data,
and :func:`read` turns that into a one-line :class:`~pipeline.errors.CacheCorruptError` naming the chunk file and
what was read from it (stores of ingest version 2 and before have no checksums). A deleted chunk file still reads as
the fill value: zarr cannot tell it from a chunk never written.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec
from zarr.storage import LocalStore

from pipeline.errors import CacheCorruptError, InputError

SCHEMA_VERSION = 2
POINTS_CHUNK = 1 << 18  # points per chunk of the flat arrays
IMAGE_BYTES_CHUNK = 1 << 20  # bytes per chunk of image_bytes (a 1920x1200 RELLIS-3D JPEG is about 1.2 MB)
IMAGE_DECODER = f"opencv {cv2.__version__} imdecode IMREAD_COLOR"
CHECKED_RAW = Crc32cCodec()  # the codec of chunks stored uncompressed: a crc32c of the chunk after it
DECODE_ERRORS = (RuntimeError, ValueError)  # what a damaged chunk raises: numcodecs' zstd, zarr's crc32c and reshape


def checked_zstd(level: int = 0) -> ZstdCodec:
    """zstd at ``level`` (0: zstd's default) with its content checksum on, the compressor of every compressed array
    calibpipe writes: a damaged chunk then fails to decode instead of decoding to other data."""
    return ZstdCodec(level=level, checksum=True)


def open_store(url: str | Path, mode: str = "r") -> zarr.Group:
    """Open a frame store from a local path or an fsspec URL; InputError if it was written with another schema."""
    group = zarr.open_group(str(url), mode=mode)
    version = group.attrs.get("schema_version")
    if version != SCHEMA_VERSION:
        raise InputError(f"{url}: frame store schema {version}, this calibpipe reads schema {SCHEMA_VERSION} "
                         "(re-run `calibpipe ingest`, or `calibpipe ingest --force`, to rewrite it)")
    return group


def create_store(path: Path, n_frames: int, attrs: dict) -> zarr.Group:
    """An empty store for ``n_frames`` frames."""
    group = zarr.open_group(str(path), mode="w")
    zstd = checked_zstd()
    group.create_array("image_bytes", shape=(0,), chunks=(IMAGE_BYTES_CHUNK,), dtype="uint8", compressors=CHECKED_RAW)
    group.create_array("image_offsets", shape=(n_frames + 1,), dtype="int64", fill_value=0, compressors=zstd)
    group.create_array("image_size", shape=(n_frames, 2), dtype="int32", fill_value=0, compressors=zstd)
    group.create_array(
        "points", shape=(0, 4), chunks=(POINTS_CHUNK, 4), dtype="float32", compressors=checked_zstd(1)
    )
    group.create_array("ring", shape=(0,), chunks=(POINTS_CHUNK,), dtype="int16", compressors=checked_zstd(1))
    group.create_array("offsets", shape=(n_frames + 1,), dtype="int64", fill_value=0, compressors=zstd)
    for name in ("image_stamp_ns", "scan_stamp_ns"):
        group.create_array(name, shape=(n_frames,), dtype="int64", fill_value=-1, compressors=zstd)
    group.create_array("sequence", shape=(n_frames,), dtype="int32", fill_value=-1, compressors=zstd)
    group.create_array("valid", shape=(n_frames,), dtype="bool", fill_value=False, compressors=zstd)
    group.attrs.update({"schema_version": SCHEMA_VERSION, "image_decoder": IMAGE_DECODER, "frames_written": 0,
                        "complete": False, **attrs})
    return group


def write_string_array(group: zarr.Group, name: str, values: list[str]) -> None:
    """A 1-D string array (zstd with its checksum), replacing one of that name."""
    array = group.create_array(name, shape=(len(values),), dtype=str, overwrite=True, compressors=checked_zstd())
    if values:
        array[:] = np.asarray(values, dtype=object)


def write_array(group: zarr.Group, name: str, values: np.ndarray) -> None:
    """An array holding ``values`` (zstd with its checksum, zarr's default chunks), replacing one of that name."""
    values = np.asarray(values)
    group.create_array(name, shape=values.shape, dtype=values.dtype, overwrite=True, compressors=checked_zstd())
    if values.size:
        group[name][...] = values


def read(array: zarr.Array, selection: Any = slice(None), what: str | None = None,
         stage: str = "ingest") -> np.ndarray:
    """``array[selection]``, or CacheCorruptError when a chunk it reads does not decode: one line naming the chunk
    file, the array and ``what`` was read (``"frame 3"``), and ``calibpipe <stage> --force`` (``stage``: the one
    that wrote the store). An error that no single chunk reproduces is not damage and is raised as it was."""
    try:
        return array[selection]
    except DECODE_ERRORS as exc:
        found = damaged_chunk(array, selection)
        if found is None:
            raise
        key, reason = found
        read_what = f"{array.path} of {what}" if what else array.path
        raise CacheCorruptError(f"{chunk_location(array, key)}: {read_what} does not decode ({reason}): the store was "
                                f"damaged after it was written; rebuild it with `calibpipe {stage} --force`") from exc


def damaged_chunk(array: zarr.Array, selection: Any = slice(None)) -> tuple[str, str] | None:
    """``(chunk key, why it does not decode)`` of the first chunk under ``selection`` (every chunk along the first
    axis that an int or slice there reaches; all chunks otherwise) that fails to decode on its own, or None."""
    grid = array.cdata_shape
    if not grid:  # a 0-d array: one chunk
        return None
    rows = _first_axis_chunks(selection, array.shape[0], array.chunks[0]) if array.shape[0] else range(0)
    for coords in itertools.product(rows, *(range(n) for n in grid[1:])):
        try:
            array.get_block_selection(coords)
        except DECODE_ERRORS as exc:
            return array.metadata.encode_chunk_key(coords), _one_line(exc)
    return None


def _first_axis_chunks(selection: Any, length: int, chunk: int) -> range:
    """The chunk indices along the first axis that ``selection`` reads (all of them for a fancy selection)."""
    first = selection[0] if isinstance(selection, tuple) and selection else selection
    if isinstance(first, (int, np.integer)):
        start = int(first) % length
        return range(start // chunk, start // chunk + 1)
    if isinstance(first, slice):
        start, stop, _ = first.indices(length)
        return range(start // chunk, (stop - 1) // chunk + 1) if stop > start else range(0)
    return range(-(-length // chunk))


def chunk_location(array: zarr.Array, key: str) -> str:
    """Where a chunk of ``array`` lies: its file for a local store, else the store URL and the chunk key."""
    if isinstance(array.store, LocalStore):
        return str(Path(array.store.root) / array.path / key)
    return f"{array.store_path}/{key}"


def _one_line(exc: BaseException) -> str:
    """A decoder's message on one line, without Python's bytes quoting (``b'Data corruption detected'``)."""
    text = re.sub(r"""\bb(['"])(.*?)\1""", r"\2", " ".join(str(exc).split()))
    return text[:160] or type(exc).__name__


def frame_points(group: zarr.Group, index: int) -> tuple[np.ndarray, np.ndarray]:
    """``(points (n, 4) float32, ring (n,) int16)`` of one frame."""
    what = f"frame {index}"
    start, stop = (int(v) for v in read(group["offsets"], slice(index, index + 2), what))
    return read(group["points"], slice(start, stop), what), read(group["ring"], slice(start, stop), what)


def decode_bgr(data: np.ndarray) -> np.ndarray | None:
    """An encoded image (JPEG or PNG bytes, uint8) as BGR uint8 (H, W, 3); None if it does not decode. The one
    decoder of the store: ingest checks every image with it and :func:`frame_image` reads with it."""
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


def frame_image_bytes(group: zarr.Group, index: int) -> np.ndarray:
    """One frame's source image file, uint8, byte for byte as it was on disk (empty for a skipped frame)."""
    what = f"frame {index}"
    start, stop = (int(v) for v in read(group["image_offsets"], slice(index, index + 2), what))
    return read(group["image_bytes"], slice(start, stop), what)


def frame_image(group: zarr.Group, index: int) -> np.ndarray:
    """One frame's RGB image, (H, W, 3) uint8, decoded from its source bytes."""
    data = frame_image_bytes(group, index)
    image = decode_bgr(data) if data.size else None
    if image is None:
        what = f"frame {index}"
        source, valid = read(group["source_image"], index, what), bool(read(group["valid"], index, what))
        raise InputError(f"frame store: frame {index} ({source}) has no decodable image"
                         + ("" if valid else " (it was skipped at ingest)"))
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def summary(group: zarr.Group) -> dict[str, Any]:
    """Counts for manifests and messages."""
    return {
        "frames": int(read(group["valid"], what="all frames").sum()),
        "points": int(group["points"].shape[0]),
        "sequences": int(group["sequences/name"].shape[0]),
        "splits": {name: int(group[f"splits/{name}"].shape[0]) for name in ("train", "val", "test")},
    }
