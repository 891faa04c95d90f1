"""PCL's Point Cloud Data files (``.pcd``, v0.5 to v0.7) -> x, y, z, intensity and ring, one file at a time.

:func:`read_pcd` returns a :class:`PcdCloud`:

- ``points``: ``(N, 3)`` float32 ``x, y, z`` in the LiDAR frame, metres, as stored (the file's own frame; see
  VIEWPOINT below);
- ``intensity``: ``(N,)`` float32, the values as stored, not rescaled (KITTI's HDL-64E clouds hold 0..1, other
  drivers 0..255 or raw counts); taken from the first field named ``intensity``, ``i`` or ``reflectance``
  (:data:`INTENSITY_FIELDS`, in that order of preference); zeros when the file has none of them;
- ``ring``: ``(N,)`` int16 beam index of a field named ``ring`` (any integer TYPE, or F holding whole numbers), or
  ``None`` when the file has no ``ring``.

Rows whose x, y or z is NaN or infinite are dropped (organised clouds, ``HEIGHT > 1``, fill the cells of missing
returns with NaN); ``(0, 0, 0)`` rows are valid floats and are kept. The points keep the file's order (row-major for
an organised cloud). Every other field (``rgb``, ``normal_x``, ``t``, ``_`` padding ...) is skipped by its SIZE,
TYPE and COUNT.

Header
    ASCII lines, ``#`` comments, in PCL's order ``VERSION FIELDS SIZE TYPE COUNT WIDTH HEIGHT VIEWPOINT POINTS DATA``;
    the data start right after the ``DATA`` line's newline. ``FIELDS``, ``SIZE``, ``TYPE``, ``WIDTH``, ``HEIGHT`` and
    ``DATA`` are required; ``COUNT`` defaults to 1 per field, ``POINTS`` to ``WIDTH * HEIGHT`` (and must equal it),
    ``VIEWPOINT`` to the identity. TYPE ``F`` has SIZE 4 or 8, ``I`` (signed) and ``U`` (unsigned) 1, 2, 4 or 8.
    ``x``, ``y``, ``z`` must be TYPE F; the fields read must have COUNT 1 and appear once.
VIEWPOINT
    ``tx ty tz qw qx qy qz``, the sensor pose the points were acquired from. Only the identity
    (``0 0 0 1 0 0 0``, or ``qw = -1``) is accepted: calibpipe reads points in the sensor frame, and a cloud
    already moved into another frame would calibrate the wrong transform.
``DATA ascii``
    one point per line, ``sum(COUNT)`` whitespace-separated numbers (``nan`` allowed).
``DATA binary``
    ``N`` packed point records, fields in header order, little endian (the byte order of every PCL writer in use);
    bytes after the last record are ignored.
``DATA binary_compressed``
    uint32 compressed size, uint32 uncompressed size (little endian), then that many bytes of LZF (liblzf's raw
    format, no block headers). Decompressed, the fields are stored *column after column*: field ``f``'s ``N x COUNT``
    values are contiguous (``N * SIZE * COUNT`` bytes, a point's COUNT values together), fields in header order.
    Decompressed by the C extension of ``python-neo-lzf`` (module ``lzf``), imported only for this kind.

Errors: a file that cannot be read, a malformed header, a field count mismatch, truncated data, an unknown DATA
kind, LZF data that does not decompress to the stated size, or a non-identity VIEWPOINT raise
:class:`~pipeline.io.rellis_files.FormatError` ``"<path>: <what was expected>"`` (one line).
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.io.rellis_files import FormatError

__all__ = ["DATA_KINDS", "INTENSITY_FIELDS", "PcdCloud", "PcdHeader", "read_pcd", "read_pcd_header"]

PathLike = str | os.PathLike

DATA_KINDS = ("ascii", "binary", "binary_compressed")
INTENSITY_FIELDS = ("intensity", "i", "reflectance")  #: read as intensity, first present wins
KEYWORDS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
IDENTITY_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
MAX_HEADER_BYTES = 1 << 16  #: the DATA line must end within this many bytes of the file's start

_DTYPES = {
    ("F", 4): "<f4",
    ("F", 8): "<f8",
    **{("I", size): f"<i{size}" for size in (1, 2, 4, 8)},
    **{("U", size): f"<u{size}" for size in (1, 2, 4, 8)},
}
_VIEWPOINT_TOL = 1e-9
_INT16 = np.iinfo(np.int16)


@dataclass(frozen=True)
class PcdHeader:
    """A parsed PCD header. ``data_offset`` is the byte offset of the data, just after the ``DATA`` line."""

    fields: tuple[str, ...]
    sizes: tuple[int, ...]
    types: tuple[str, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    points: int
    viewpoint: tuple[float, ...]
    data: str
    data_offset: int

    def dtype(self, index: int) -> np.dtype:
        """The numpy dtype of one value of field ``index`` (little endian)."""
        return np.dtype(_DTYPES[(self.types[index], self.sizes[index])])

    @property
    def point_bytes(self) -> int:
        """Bytes of one point record (``sum(SIZE * COUNT)``)."""
        return sum(size * count for size, count in zip(self.sizes, self.counts))


@dataclass(frozen=True, eq=False)
class PcdCloud:
    """The finite points of a PCD file (see the module docstring); ``width`` x ``height`` is the header's grid
    (``height > 1``: organised), ``dropped`` how many of its points had a non-finite x, y or z, ``intensity_field``
    the field intensity came from (``None``: none, all zeros), ``fields`` every field name of the file."""

    points: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray | None
    width: int
    height: int
    dropped: int
    intensity_field: str | None
    fields: tuple[str, ...]


# ---------------------------------------------------------------------------------------------------- header
def _header_lines(path: PathLike, raw: bytes) -> tuple[list[tuple[int, str, list[str]]], int]:
    """``(line number, keyword, values)`` of each non-comment header line up to and including ``DATA``, and the byte
    offset of the data (just after the ``DATA`` line)."""
    limit = min(len(raw), MAX_HEADER_BYTES)
    lines = []
    offset = 0
    lineno = 0
    while offset < limit:
        end = raw.find(b"\n", offset, limit)
        if end < 0:
            if len(raw) > limit:
                break
            end = len(raw)  # a last line without its newline (an empty cloud)
        lineno += 1
        try:
            text = raw[offset:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise FormatError(path, f"header line {lineno} is not ASCII text: expected a PCD header") from None
        offset = end + 1
        if not text or text.startswith("#"):
            continue
        keyword, *values = text.split()
        lines.append((lineno, keyword, values))
        if keyword == "DATA":
            return lines, min(offset, len(raw))
    raise FormatError(path, f"no DATA line in the first {MAX_HEADER_BYTES} bytes: expected a PCD header")


def _ints(path: PathLike, keyword: str, values: list[str]) -> list[int]:
    try:
        return [int(v) for v in values]
    except ValueError:
        raise FormatError(path, f"{keyword}: expected whole numbers, got {' '.join(values)[:60]!r}") from None


def _one_int(path: PathLike, keyword: str, values: list[str]) -> int:
    numbers = _ints(path, keyword, values)
    if len(numbers) != 1 or numbers[0] < 0:
        raise FormatError(path, f"{keyword}: expected one non-negative whole number, got {' '.join(values)[:60]!r}")
    return numbers[0]


def _viewpoint(path: PathLike, values: list[str] | None) -> tuple[float, ...]:
    if values is None:
        return IDENTITY_VIEWPOINT
    try:
        vp = tuple(float(v) for v in values)
    except ValueError:
        vp = ()
    if len(vp) != 7 or not all(math.isfinite(v) for v in vp):
        raise FormatError(path, f"VIEWPOINT: expected 7 numbers 'tx ty tz qw qx qy qz', got {' '.join(values)[:60]!r}")
    t, qw, qv = vp[:3], vp[3], vp[4:]
    if max(map(abs, t + qv)) > _VIEWPOINT_TOL or abs(abs(qw) - 1.0) > _VIEWPOINT_TOL:
        raise FormatError(path, f"VIEWPOINT {' '.join(values)} is not the identity (0 0 0 1 0 0 0): the points were "
                                "moved out of the sensor frame; expected a cloud in the LiDAR's own frame")
    return vp


def _parse_header(path: PathLike, raw: bytes) -> PcdHeader:
    found: dict[str, list[str]] = {}
    lines, data_offset = _header_lines(path, raw)
    for lineno, keyword, values in lines:
        if keyword not in KEYWORDS:
            raise FormatError(path, f"header line {lineno}: unknown keyword {keyword[:30]!r}, expected one of "
                                    f"{' '.join(KEYWORDS)}")
        if keyword in found:
            raise FormatError(path, f"header line {lineno}: {keyword} given twice")
        found[keyword] = values
    missing = [k for k in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT") if k not in found]
    if missing:
        raise FormatError(path, f"header has no {' '.join(missing)} line: expected a PCD header")
    fields = tuple(found["FIELDS"])
    if not fields:
        raise FormatError(path, "FIELDS names no field")
    sizes = _ints(path, "SIZE", found["SIZE"])
    types = found["TYPE"]
    counts = _ints(path, "COUNT", found["COUNT"]) if "COUNT" in found else [1] * len(fields)
    for keyword, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != len(fields):
            names = " ".join(fields)[:60]
            raise FormatError(path, f"field count mismatch: FIELDS names {len(fields)} fields ({names}) but {keyword} "
                                    f"has {len(values)} values")
    for name, kind, size, count in zip(fields, types, sizes, counts):
        if (kind, size) not in _DTYPES:
            raise FormatError(path, f"field {name!r}: TYPE {kind} SIZE {size} is not a PCD type (expected F 4/8, or "
                                    "I or U 1/2/4/8)")
        if count < 1:
            raise FormatError(path, f"field {name!r}: COUNT {count}, expected 1 or more")
    width = _one_int(path, "WIDTH", found["WIDTH"])
    height = _one_int(path, "HEIGHT", found["HEIGHT"])
    points = _one_int(path, "POINTS", found["POINTS"]) if "POINTS" in found else width * height
    if points != width * height:
        raise FormatError(path, f"POINTS {points} differs from WIDTH x HEIGHT = {width} x {height} = {width * height}")
    viewpoint = _viewpoint(path, found.get("VIEWPOINT"))
    data = " ".join(found["DATA"])
    if data.lower() not in DATA_KINDS:
        raise FormatError(path, f"unknown DATA kind {data[:40]!r}, expected one of {', '.join(DATA_KINDS)}")
    return PcdHeader(fields, tuple(sizes), tuple(types), tuple(counts), width, height, points, viewpoint,
                     data.lower(), data_offset)


def _read_bytes(path: PathLike, size: int = -1) -> bytes:
    """The file's bytes (its first ``size`` bytes when ``size >= 0``)."""
    try:
        with open(path, "rb") as f:
            return f.read(size)
    except OSError as exc:
        raise FormatError(path, f"cannot read the file ({exc.strerror})") from None


def read_pcd_header(path: PathLike) -> PcdHeader:
    """The header of a PCD file, checked as :func:`read_pcd` checks it (the data are not read)."""
    return _parse_header(path, _read_bytes(path, MAX_HEADER_BYTES + 1))


# ---------------------------------------------------------------------------------------------------- data
def _binary_columns(path: PathLike, raw: bytes, header: PcdHeader, wanted: list[int]) -> dict[int, np.ndarray]:
    n, step = header.points, header.point_bytes
    available = len(raw) - header.data_offset
    if available < n * step:
        raise FormatError(path, f"DATA binary: expected {n} points x {step} bytes = {n * step} bytes after the header, "
                                f"found {available} (truncated)")
    offsets = np.cumsum([0, *(s * c for s, c in zip(header.sizes, header.counts))])[:-1]
    record = np.dtype({
        "names": [f"f{i}" for i in wanted],
        "formats": [header.dtype(i) for i in wanted],
        "offsets": [int(offsets[i]) for i in wanted],
        "itemsize": step,
    })
    table = np.frombuffer(raw, dtype=record, count=n, offset=header.data_offset)
    return {i: table[f"f{i}"] for i in wanted}


def _lzf_decompress(path: PathLike, payload: bytes, size: int) -> bytes:
    try:
        import lzf
    except ImportError:
        raise InputError(f"{path}: DATA binary_compressed needs the LZF decompressor of the python-neo-lzf package "
                         "(pip install python-neo-lzf)") from None
    try:
        out = lzf.decompress(payload, size)
    except ValueError:
        out = b""
    if out is None:
        raise FormatError(path, f"DATA binary_compressed: the LZF data decompress to more than the stated {size} bytes")
    if len(out) != size:
        raise FormatError(path, f"DATA binary_compressed: the LZF data do not decompress to the stated {size} bytes "
                                "(corrupt or truncated)")
    return out


def _compressed_columns(path: PathLike, raw: bytes, header: PcdHeader, wanted: list[int]) -> dict[int, np.ndarray]:
    n, step, start = header.points, header.point_bytes, header.data_offset
    if len(raw) - start < 8:
        raise FormatError(path, "DATA binary_compressed: expected uint32 compressed and uncompressed sizes after the "
                                f"header, found {len(raw) - start} bytes (truncated)")
    compressed, uncompressed = struct.unpack_from("<II", raw, start)
    if uncompressed != n * step:
        raise FormatError(path, f"DATA binary_compressed: uncompressed size {uncompressed} bytes, expected {n} points "
                                f"x {step} bytes = {n * step}")
    available = len(raw) - start - 8
    if available < compressed:
        raise FormatError(path, f"DATA binary_compressed: expected {compressed} bytes of LZF data, found {available} "
                                "(truncated)")
    data = _lzf_decompress(path, raw[start + 8:start + 8 + compressed], uncompressed) if uncompressed else b""
    columns = {}
    block = 0
    for i, (size, count) in enumerate(zip(header.sizes, header.counts)):
        if i in wanted:
            columns[i] = np.frombuffer(data, dtype=header.dtype(i), count=n, offset=block)  # COUNT 1 (checked)
        block += n * size * count
    return columns


def _ascii_columns(path: PathLike, raw: bytes, header: PcdHeader, wanted: list[int]) -> dict[int, np.ndarray]:
    try:
        text = raw[header.data_offset:].decode("ascii")
    except UnicodeDecodeError:
        raise FormatError(path, "DATA ascii: the data are not ASCII text") from None
    rows = [line.split() for line in text.splitlines() if line.strip()]
    width = sum(header.counts)
    if len(rows) != header.points:
        raise FormatError(path, f"DATA ascii: expected {header.points} point lines, found {len(rows)}")
    for number, row in enumerate(rows, start=1):
        if len(row) != width:
            raise FormatError(path, f"DATA ascii: point line {number} has {len(row)} values, expected {width} "
                                    f"(the sum of COUNT)")
    try:
        table = np.array(rows, dtype=np.float64).reshape(header.points, width)
    except ValueError:
        bad = next(v for row in rows for v in row if not _is_number(v))
        raise FormatError(path, f"DATA ascii: {bad[:30]!r} is not a number") from None
    starts = np.cumsum([0, *header.counts])[:-1]
    return {i: table[:, starts[i]] for i in wanted}


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


_READERS = {"ascii": _ascii_columns, "binary": _binary_columns, "binary_compressed": _compressed_columns}


# ---------------------------------------------------------------------------------------------------- the cloud
def _field_index(path: PathLike, header: PcdHeader, name: str) -> int | None:
    indices = [i for i, field in enumerate(header.fields) if field == name]
    if not indices:
        return None
    if len(indices) > 1:
        raise FormatError(path, f"field {name!r} appears {len(indices)} times in FIELDS, expected once")
    i = indices[0]
    if header.counts[i] != 1:
        raise FormatError(path, f"field {name!r} has COUNT {header.counts[i]}, expected 1")
    return i


def _ring(path: PathLike, values: np.ndarray) -> np.ndarray:
    if values.size:
        low, high = values.min(), values.max()
        whole = values.dtype.kind in "iu" or bool(np.all(np.isfinite(values)) and np.all(values == np.round(values)))
        if not whole or low < _INT16.min or high > _INT16.max:
            raise FormatError(path, f"field 'ring': expected whole beam numbers in [{_INT16.min}, {_INT16.max}], "
                                    f"got values in [{low}, {high}]")
    return values.astype(np.int16)


def read_pcd(path: PathLike) -> PcdCloud:
    """The finite points, intensity and ring of a PCD file (see the module docstring)."""
    raw = _read_bytes(path)
    header = _parse_header(path, raw)
    xyz = [_field_index(path, header, axis) for axis in "xyz"]
    if None in xyz:
        raise FormatError(path, f"FIELDS must include x, y and z, found {' '.join(header.fields)[:80]}")
    for axis, i in zip("xyz", xyz):
        if header.types[i] != "F":
            raise FormatError(path, f"field {axis!r} has TYPE {header.types[i]}, expected F (float)")
    intensity_name = next((name for name in INTENSITY_FIELDS if name in header.fields), None)
    intensity_index = _field_index(path, header, intensity_name) if intensity_name else None
    ring_index = _field_index(path, header, "ring")
    wanted = [i for i in (*xyz, intensity_index, ring_index) if i is not None]
    columns = _READERS[header.data](path, raw, header, wanted)

    n = header.points
    points = np.empty((n, 3), dtype=np.float32)
    for axis, i in enumerate(xyz):
        points[:, axis] = columns[i]
    keep = None  # a boolean mask of the finite rows, when some are not (np.isfinite(a).all(axis=1) is 50x slower)
    if not np.isfinite(points).all():
        keep = np.isfinite(points[:, 0]) & np.isfinite(points[:, 1]) & np.isfinite(points[:, 2])
    if keep is not None:
        points = points[keep]
    if intensity_index is None:
        intensity = np.zeros(len(points), dtype=np.float32)
    else:
        values = columns[intensity_index]
        intensity = np.array(values if keep is None else values[keep], dtype=np.float32)
    ring = None
    if ring_index is not None:
        values = columns[ring_index]
        ring = _ring(path, values if keep is None else values[keep])
    return PcdCloud(points, intensity, ring, header.width, header.height, n - len(points), intensity_name,
                    header.fields)
