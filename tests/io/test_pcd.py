"""Tests for pipeline.io.pcd: round trips of PCD files written here in all three DATA kinds, organised clouds, extra
and missing fields, every malformed input, and the real CLAIM KITTI cloud."""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import lzf
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.io.pcd import INTENSITY_FIELDS, read_pcd, read_pcd_header
from pipeline.io.rellis_files import FormatError

KINDS = ("ascii", "binary", "binary_compressed")
CLAIM_CLOUD = Path("claim/example_dataset/KITTI/pcd/000000.pcd")
_TYPES = {"f": "F", "i": "I", "u": "U"}


# ---------------------------------------------------------------------------------------------------- a PCD writer
def lzf_literal_only(data: bytes) -> bytes:
    """Valid LZF that uses literal runs only: a control byte ``length - 1`` (0..31), then up to 32 bytes."""
    out = bytearray()
    for start in range(0, len(data), 32):
        run = data[start:start + 32]
        out.append(len(run) - 1)
        out += run
    return bytes(out)


def lzf_compress(data: bytes) -> bytes:
    """liblzf's own compressor (back references); the literal-only form where it finds nothing to shorten."""
    packed = lzf.compress(data) if data else b""
    return lzf_literal_only(data) if packed is None else packed


def pcd_bytes(columns: list[tuple[str, np.ndarray]], kind: str, *, width: int | None = None, height: int = 1,
              viewpoint: str | None = "0 0 0 1 0 0 0", compress=lzf_compress, header_extra: str = "") -> bytes:
    """A PCD file of ``(name, values)`` columns (``values`` ``(N,)`` or ``(N, COUNT)``, its dtype gives SIZE and
    TYPE; names may repeat), written as PCL writes each DATA kind."""
    arrays = [(name, np.asarray(v)[:, None] if np.ndim(v) == 1 else np.asarray(v)) for name, v in columns]
    n = len(arrays[0][1])
    width = n // height if width is None else width
    lines = [
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION 0.7",
        "FIELDS " + " ".join(name for name, _ in arrays),
        "SIZE " + " ".join(str(a.dtype.itemsize) for _, a in arrays),
        "TYPE " + " ".join(_TYPES[a.dtype.kind] for _, a in arrays),
        "COUNT " + " ".join(str(a.shape[1]) for _, a in arrays),
        f"WIDTH {width}",
        f"HEIGHT {height}",
        *([f"VIEWPOINT {viewpoint}"] if viewpoint is not None else []),
        f"POINTS {n}",
        *([header_extra] if header_extra else []),
        f"DATA {kind}",
    ]
    header = ("\n".join(lines) + "\n").encode("ascii")
    if kind == "ascii":
        rows = [" ".join(_text(v) for _, a in arrays for v in a[i]) for i in range(n)]
        return header + "".join(row + "\n" for row in rows).encode("ascii")
    if kind == "binary":
        record = np.dtype([(f"c{j}", a.dtype.newbyteorder("<"), (a.shape[1],)) for j, (_, a) in enumerate(arrays)])
        table = np.zeros(n, dtype=record)
        for j, (_, a) in enumerate(arrays):
            table[f"c{j}"] = a
        return header + table.tobytes()
    body = b"".join(np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).tobytes() for _, a in arrays)
    packed = compress(body)
    return header + struct.pack("<II", len(packed), len(body)) + packed


def _text(value) -> str:
    return repr(float(value)) if isinstance(value, np.floating) else str(int(value))


def write(path: Path, *args, **kwargs) -> Path:
    path.write_bytes(pcd_bytes(*args, **kwargs))
    return path


def xyzir(rng: np.random.Generator, n: int) -> list[tuple[str, np.ndarray]]:
    return [
        ("x", rng.normal(0, 20, n).astype(np.float32)),
        ("y", rng.normal(0, 20, n).astype(np.float32)),
        ("z", rng.normal(0, 2, n).astype(np.float32)),
        ("intensity", rng.uniform(0, 1, n).astype(np.float32)),
        ("ring", rng.integers(0, 64, n).astype(np.uint16)),
    ]


def one_line_error(path: Path, match: str, error: type[Exception] = FormatError) -> str:
    with pytest.raises(error) as info:
        read_pcd(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message, message
    assert match in message, message
    return message


# ---------------------------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("kind", KINDS)
def test_round_trip(tmp_path, rng, kind):
    cols = xyzir(rng, 500)
    cloud = read_pcd(write(tmp_path / "a.pcd", cols, kind))
    assert cloud.points.dtype == np.float32 and cloud.points.shape == (500, 3)
    assert cloud.intensity.dtype == np.float32 and cloud.ring.dtype == np.int16
    np.testing.assert_array_equal(cloud.points, np.stack([cols[0][1], cols[1][1], cols[2][1]], axis=1))
    np.testing.assert_array_equal(cloud.intensity, cols[3][1])
    np.testing.assert_array_equal(cloud.ring, cols[4][1])
    assert (cloud.width, cloud.height, cloud.dropped) == (500, 1, 0)
    assert cloud.intensity_field == "intensity" and cloud.fields == ("x", "y", "z", "intensity", "ring")
    assert cloud.points.flags.writeable and cloud.intensity.flags.writeable and cloud.ring.flags.writeable


def test_binary_compressed_back_references(tmp_path, rng):
    """Runs of repeated values and of zero bytes, which liblzf's compressor shortens with back references (the zero
    runs with overlapping ones: offset 1, copied byte by byte)."""
    cols = xyzir(rng, 4000)
    for _, values in cols:
        values[:] = np.repeat(values[::8], 8)
    cols[2][1][1000:3000] = 0.0
    body = b"".join(v.tobytes() for _, v in cols)
    assert len(lzf.compress(body)) < 0.5 * len(body)
    cloud = read_pcd(write(tmp_path / "a.pcd", cols, "binary_compressed"))
    np.testing.assert_array_equal(cloud.points[:, 0], cols[0][1])
    np.testing.assert_array_equal(cloud.ring, cols[4][1])


def test_binary_compressed_literal_only(tmp_path, rng):
    cols = xyzir(rng, 333)
    cloud = read_pcd(write(tmp_path / "a.pcd", cols, "binary_compressed", compress=lzf_literal_only))
    np.testing.assert_array_equal(cloud.points[:, 2], cols[2][1])
    np.testing.assert_array_equal(cloud.intensity, cols[3][1])


@pytest.mark.parametrize("kind", KINDS)
def test_empty_cloud(tmp_path, kind):
    empty = [(axis, np.zeros(0, np.float32)) for axis in "xyz"]
    cloud = read_pcd(write(tmp_path / "a.pcd", empty, kind))
    assert cloud.points.shape == (0, 3) and cloud.intensity.shape == (0,) and cloud.ring is None


@pytest.mark.parametrize("kind", KINDS)
def test_organised_cloud_drops_non_finite_rows(tmp_path, rng, kind):
    height, width = 4, 6
    cols = xyzir(rng, height * width)
    bad = {"x": [0, 7], "y": [8], "z": [23]}
    for name, values in cols[:3]:
        values[bad[name]] = np.nan
    cols[2][1][13] = np.inf
    cols[0][1][5] = -np.inf
    cols[0][1][3] = cols[1][1][3] = cols[2][1][3] = 0.0  # a (0, 0, 0) row is a valid point
    keep = np.ones(height * width, bool)
    keep[[0, 7, 8, 23, 13, 5]] = False
    cloud = read_pcd(write(tmp_path / "a.pcd", cols, kind, height=height))
    assert (cloud.width, cloud.height, cloud.dropped) == (width, height, 6)
    np.testing.assert_array_equal(cloud.points, np.stack([c[1] for c in cols[:3]], axis=1)[keep])
    np.testing.assert_array_equal(cloud.intensity, cols[3][1][keep])
    np.testing.assert_array_equal(cloud.ring, cols[4][1][keep])
    assert np.isfinite(cloud.points).all()


@pytest.mark.parametrize("kind", KINDS)
def test_missing_intensity_is_zero(tmp_path, rng, kind):
    cols = xyzir(rng, 50)[:3]
    cloud = read_pcd(write(tmp_path / "a.pcd", cols, kind))
    assert cloud.intensity_field is None and cloud.ring is None
    assert cloud.intensity.dtype == np.float32
    np.testing.assert_array_equal(cloud.intensity, np.zeros(50, np.float32))


@pytest.mark.parametrize("name", ["i", "reflectance"])
def test_intensity_aliases(tmp_path, rng, name):
    cols = xyzir(rng, 40)
    cols[3] = (name, cols[3][1])
    cloud = read_pcd(write(tmp_path / "a.pcd", cols, "binary"))
    assert cloud.intensity_field == name
    np.testing.assert_array_equal(cloud.intensity, cols[3][1])


def test_intensity_preferred_over_its_aliases(tmp_path, rng):
    assert INTENSITY_FIELDS == ("intensity", "i", "reflectance")
    cols = xyzir(rng, 40)
    reflectance = np.full(40, 7.0, np.float32)
    cloud = read_pcd(write(tmp_path / "a.pcd", [("reflectance", reflectance), *cols], "binary"))
    assert cloud.intensity_field == "intensity"
    np.testing.assert_array_equal(cloud.intensity, cols[3][1])


@pytest.mark.parametrize("kind", KINDS)
def test_extra_fields_skipped(tmp_path, rng, kind):
    """rgb, normals with COUNT 3, a float64 time, padding ``_`` twice, a uint8 intensity, an int8 ring, shuffled."""
    n = 64
    x, y, z, _, _ = (values for _, values in xyzir(rng, n))
    intensity = rng.integers(0, 256, n).astype(np.uint8)
    ring = rng.integers(-5, 100, n).astype(np.int8)
    cols = [
        ("rgb", rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)),
        ("z", z),
        ("normal", rng.normal(0, 1, (n, 3)).astype(np.float32)),
        ("_", np.zeros((n, 3), np.uint8)),
        ("x", x),
        ("t", rng.uniform(0, 0.1, n)),
        ("intensity", intensity),
        ("_", np.zeros(n, np.int16)),
        ("ring", ring),
        ("y", y),
        ("label", rng.integers(-2**62, 2**62, n, dtype=np.int64)),
    ]
    cloud = read_pcd(write(tmp_path / "a.pcd", cols, kind))
    np.testing.assert_array_equal(cloud.points, np.stack([x, y, z], axis=1))
    np.testing.assert_array_equal(cloud.intensity, intensity.astype(np.float32))
    np.testing.assert_array_equal(cloud.ring, ring.astype(np.int16))
    assert cloud.fields[:3] == ("rgb", "z", "normal")


@pytest.mark.parametrize("kind", KINDS)
def test_float64_xyz_and_float_ring(tmp_path, rng, kind):
    xyz = rng.normal(0, 30, (20, 3))
    ring = rng.integers(0, 128, 20).astype(np.float32)
    cols = [("x", xyz[:, 0]), ("y", xyz[:, 1]), ("z", xyz[:, 2]), ("ring", ring)]
    cloud = read_pcd(write(tmp_path / "a.pcd", cols, kind))
    np.testing.assert_array_equal(cloud.points, xyz.astype(np.float32))
    np.testing.assert_array_equal(cloud.ring, ring.astype(np.int16))


def test_header_variants(tmp_path, rng):
    """No VERSION/COUNT/POINTS/VIEWPOINT lines, CRLF line ends, comments and blank lines, VIEWPOINT with qw = -1."""
    cols = xyzir(rng, 10)[:4]
    body = pcd_bytes(cols, "binary").split(b"DATA binary\n", 1)[1]
    header = (b"# comment\r\nFIELDS x y z intensity\r\nSIZE 4 4 4 4\r\n\r\nTYPE F F F F\r\n# another\r\nWIDTH 10\r\n"
              b"HEIGHT 1\r\nDATA binary\r\n")
    (tmp_path / "a.pcd").write_bytes(header + body)
    cloud = read_pcd(tmp_path / "a.pcd")
    np.testing.assert_array_equal(cloud.intensity, cols[3][1])
    cloud = read_pcd(write(tmp_path / "b.pcd", cols, "ascii", viewpoint="0 0 0 -1 0 0 0"))
    np.testing.assert_array_equal(cloud.points[:, 0], cols[0][1])
    cloud = read_pcd(write(tmp_path / "c.pcd", cols, "binary", viewpoint=None))
    assert len(cloud.points) == 10


def test_read_pcd_header(tmp_path, rng):
    path = write(tmp_path / "a.pcd", xyzir(rng, 12), "binary_compressed", height=3)
    header = read_pcd_header(path)
    assert header.fields == ("x", "y", "z", "intensity", "ring")
    assert header.sizes == (4, 4, 4, 4, 2) and header.types == ("F", "F", "F", "F", "U")
    assert header.counts == (1,) * 5 and header.point_bytes == 18
    assert (header.width, header.height, header.points, header.data) == (4, 3, 12, "binary_compressed")
    assert header.viewpoint == (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    assert path.read_bytes()[header.data_offset - len(b"DATA binary_compressed\n"):header.data_offset] == \
        b"DATA binary_compressed\n"


# ---------------------------------------------------------------------------------------------------- bad input
HEADER = ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
          "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n")
BODY = "1 2 3\n4 5 6\n"


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("FIELDS x y z\n", "", "header has no FIELDS line"),
        ("TYPE F F F\n", "", "header has no TYPE line"),
        ("WIDTH 2\n", "WIDTH 2\nCOLOR 1\n", "header line 7: unknown keyword 'COLOR'"),
        ("WIDTH 2\n", "WIDTH 2\nWIDTH 2\n", "header line 7: WIDTH given twice"),
        ("FIELDS x y z\n", "FIELDS\n", "FIELDS names no field"),
        ("SIZE 4 4 4\n", "SIZE 4 4 four\n", "SIZE: expected whole numbers"),
        ("SIZE 4 4 4\n", "SIZE 4 4\n", "field count mismatch: FIELDS names 3 fields (x y z) but SIZE has 2 values"),
        ("TYPE F F F\n", "TYPE F F F F\n", "field count mismatch: FIELDS names 3 fields (x y z) but TYPE has 4"),
        ("COUNT 1 1 1\n", "COUNT 1 1\n", "but COUNT has 2 values"),
        ("SIZE 4 4 4\n", "SIZE 4 4 2\n", "field 'z': TYPE F SIZE 2 is not a PCD type"),
        ("TYPE F F F\n", "TYPE F F X\n", "field 'z': TYPE X SIZE 4 is not a PCD type"),
        ("SIZE 4 4 4\nTYPE F F F\n", "SIZE 4 4 3\nTYPE F F U\n", "field 'z': TYPE U SIZE 3 is not a PCD type"),
        ("COUNT 1 1 1\n", "COUNT 1 1 0\n", "field 'z': COUNT 0, expected 1 or more"),
        ("WIDTH 2\n", "WIDTH -2\n", "WIDTH: expected one non-negative whole number"),
        ("HEIGHT 1\n", "HEIGHT 1 1\n", "HEIGHT: expected one non-negative whole number"),
        ("HEIGHT 1\n", "HEIGHT one\n", "HEIGHT: expected whole numbers"),
        ("POINTS 2\n", "POINTS 3\n", "POINTS 3 differs from WIDTH x HEIGHT = 2 x 1 = 2"),
        ("DATA ascii\n", "DATA binary_lz4\n", "unknown DATA kind 'binary_lz4', expected one of ascii, binary, "
                                              "binary_compressed"),
        ("VIEWPOINT 0 0 0 1 0 0 0\n", "VIEWPOINT 0 0 0 1 0 0\n", "VIEWPOINT: expected 7 numbers"),
        ("VIEWPOINT 0 0 0 1 0 0 0\n", "VIEWPOINT 0 0 0 1 0 0 nan\n", "VIEWPOINT: expected 7 numbers"),
        ("FIELDS x y z\n", "FIELDS x y w\n", "FIELDS must include x, y and z, found x y w"),
        ("FIELDS x y z\n", "FIELDS x y x\n", "field 'x' appears 2 times in FIELDS, expected once"),
        ("TYPE F F F\n", "TYPE F F I\n", "field 'z' has TYPE I, expected F (float)"),
        ("COUNT 1 1 1\nWIDTH 2\n", "COUNT 1 1 2\nWIDTH 2\n", "field 'z' has COUNT 2, expected 1"),
    ],
)
def test_malformed_header(tmp_path, old, new, match):
    assert old in HEADER
    (tmp_path / "a.pcd").write_text(HEADER.replace(old, new) + BODY)
    one_line_error(tmp_path / "a.pcd", match)


@pytest.mark.parametrize("viewpoint",
                         ["1 0 0 1 0 0 0", "0 0 0.5 1 0 0 0", "0 0 0 0 0 0 1", "0 0 0 0.7071068 0.7071068 0 0"])
def test_non_identity_viewpoint_refused(tmp_path, rng, viewpoint):
    path = write(tmp_path / "a.pcd", xyzir(rng, 5), "binary", viewpoint=viewpoint)
    one_line_error(path, f"VIEWPOINT {viewpoint} is not the identity (0 0 0 1 0 0 0)")


def test_not_a_pcd_file(tmp_path):
    (tmp_path / "a.pcd").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    one_line_error(tmp_path / "a.pcd", "header line 1 is not ASCII text: expected a PCD header")
    (tmp_path / "b.pcd").write_text("VERSION 0.7\nFIELDS x y z\n")
    one_line_error(tmp_path / "b.pcd", "no DATA line in the first 65536 bytes")
    (tmp_path / "c.pcd").write_bytes(b"x" * 70000)
    one_line_error(tmp_path / "c.pcd", "no DATA line in the first 65536 bytes")
    (tmp_path / "d.pcd").write_bytes(b"")
    one_line_error(tmp_path / "d.pcd", "no DATA line")
    one_line_error(tmp_path / "missing.pcd", "cannot read the file (No such file or directory)")
    with pytest.raises(FormatError, match="cannot read the file"):
        read_pcd_header(tmp_path / "missing.pcd")


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("1 2 3\n", "DATA ascii: expected 2 point lines, found 1"),
        ("1 2 3\n4 5 6\n7 8 9\n", "DATA ascii: expected 2 point lines, found 3"),
        ("1 2 3\n4 5\n", "DATA ascii: point line 2 has 2 values, expected 3 (the sum of COUNT)"),
        ("1 2 3\n4 5 6 7\n", "point line 2 has 4 values"),
        ("1 2 3\n4 five 6\n", "DATA ascii: 'five' is not a number"),
        ("1 2 3\n4 5 6\xe9\n", "DATA ascii: the data are not ASCII text"),
    ],
)
def test_bad_ascii_data(tmp_path, body, match):
    (tmp_path / "a.pcd").write_bytes((HEADER + body).encode("latin-1"))
    one_line_error(tmp_path / "a.pcd", match)


def test_truncated_binary(tmp_path, rng):
    data = pcd_bytes(xyzir(rng, 10), "binary")
    (tmp_path / "a.pcd").write_bytes(data[:-1])
    one_line_error(tmp_path / "a.pcd", "DATA binary: expected 10 points x 18 bytes = 180 bytes after the header, found "
                                       "179 (truncated)")
    (tmp_path / "b.pcd").write_bytes(data + b"\0" * 7)  # bytes after the records are ignored
    assert len(read_pcd(tmp_path / "b.pcd").points) == 10


def compressed_parts(data: bytes) -> tuple[bytes, int, int, bytes]:
    start = data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    compressed, uncompressed = struct.unpack_from("<II", data, start)
    return data[:start], compressed, uncompressed, data[start + 8:]


def test_bad_binary_compressed(tmp_path, rng):
    data = pcd_bytes(xyzir(rng, 100), "binary_compressed")
    header, compressed, uncompressed, payload = compressed_parts(data)
    assert uncompressed == 1800 and len(payload) == compressed
    cases = {
        "sizes": (header + b"\1\0\0", "expected uint32 compressed and uncompressed sizes after the header, found 3 "
                                     "bytes (truncated)"),
        "none": (header, "found 0 bytes (truncated)"),
        "payload": (data[:-10], f"expected {compressed} bytes of LZF data, found {compressed - 10} (truncated)"),
        "stated size": (header + struct.pack("<II", compressed, 1700) + payload,
                        "uncompressed size 1700 bytes, expected 100 points x 18 bytes = 1800"),
        "corrupt": (header + struct.pack("<II", compressed, uncompressed) + b"\xff" * compressed,
                    "do not decompress to the stated 1800 bytes (corrupt or truncated)"),
    }
    for name, (content, match) in cases.items():
        (tmp_path / f"{name}.pcd").write_bytes(content)
        one_line_error(tmp_path / f"{name}.pcd", match)


def test_lzf_stream_of_the_wrong_length(tmp_path, rng):
    """Valid LZF that decompresses to fewer, or more, bytes than the header states."""
    cols = xyzir(rng, 100)
    body = b"".join(v.tobytes() for _, v in cols)
    header = compressed_parts(pcd_bytes(cols, "binary_compressed"))[0]
    for name, stream, match in [
        ("short", lzf_literal_only(body[:-32]), "do not decompress to the stated 1800 bytes (corrupt or truncated)"),
        ("long", lzf_literal_only(body + b"\0" * 5), "decompress to more than the stated 1800 bytes"),
        ("empty", b"", "do not decompress to the stated 1800 bytes"),
    ]:
        (tmp_path / f"{name}.pcd").write_bytes(header + struct.pack("<II", len(stream), len(body)) + stream)
        one_line_error(tmp_path / f"{name}.pcd", match)


def test_ring_out_of_range_or_fractional(tmp_path, rng):
    cols = xyzir(rng, 8)
    cols[4] = ("ring", np.array([0, 1, 2, 40000, 3, 4, 5, 6], np.uint16))
    one_line_error(write(tmp_path / "a.pcd", cols, "binary"), "field 'ring': expected whole beam numbers in "
                                                              "[-32768, 32767], got values in [0, 40000]")
    cols[4] = ("ring", np.array([0, 1, 2.5, 3, 4, 5, 6, 7], np.float32))
    one_line_error(write(tmp_path / "b.pcd", cols, "binary_compressed"), "field 'ring': expected whole beam numbers")
    cols[4] = ("ring", np.array([0, 1, np.nan, 3, 4, 5, 6, 7], np.float32))
    one_line_error(write(tmp_path / "c.pcd", cols, "ascii"), "field 'ring': expected whole beam numbers")


def test_without_the_lzf_package(tmp_path, rng, monkeypatch):
    compressed = write(tmp_path / "a.pcd", xyzir(rng, 10), "binary_compressed")
    plain = write(tmp_path / "b.pcd", xyzir(rng, 10), "binary")
    monkeypatch.setitem(sys.modules, "lzf", None)  # `import lzf` raises ImportError
    message = one_line_error(compressed, "DATA binary_compressed needs the LZF decompressor", error=InputError)
    assert "pip install python-neo-lzf" in message
    assert len(read_pcd(plain).points) == 10


# ---------------------------------------------------------------------------------------------------- real data
def test_real_claim_kitti_cloud(realdata):
    path = realdata / CLAIM_CLOUD
    if not path.is_file():
        pytest.skip(f"{path} not found")
    header = read_pcd_header(path)
    assert header.fields == ("x", "y", "z", "intensity") and header.data == "binary_compressed"
    cloud = read_pcd(path)
    assert 120_000 <= len(cloud.points) <= 125_000 and cloud.dropped == 0 and cloud.height == 1
    assert cloud.width == len(cloud.points) == header.points
    assert np.isfinite(cloud.points).all() and np.isfinite(cloud.intensity).all()
    assert cloud.intensity.min() >= 0 and cloud.intensity.max() <= 1 and cloud.intensity.std() > 0.05
    assert cloud.ring is None and cloud.intensity_field == "intensity"
    # an HDL-64E scan on a street: 360 degrees out to ~80 m, the sensor 1.73 m above the road
    r = np.linalg.norm(cloud.points[:, :2], axis=1)
    assert 60 < r.max() < 130 and 2 < np.median(r) < 20
    z = cloud.points[:, 2]
    assert -2.5 < np.percentile(z, 5) < -1.2 and np.median(z) < 0 and z.max() < 10
    azimuth = np.degrees(np.arctan2(cloud.points[:, 1], cloud.points[:, 0]))
    assert np.histogram(azimuth, bins=36, range=(-180, 180))[0].min() > 100
