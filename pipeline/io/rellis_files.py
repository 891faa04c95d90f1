"""Readers and writers for RELLIS-3D's files: the bytes on disk, one file at a time.

No directory walking and no image/scan pairing here (another module does that). Every reader raises
:class:`FormatError` (a ``ValueError``) with a one-line message ``"<path>: <what was expected>"``; writers raise
``ValueError`` on bad arguments. Facts below were checked on the real example files of sequence 00000, frame 104.

Formats
-------
``NNNNNN.bin`` (LiDAR, KITTI style)
    float32 little-endian rows ``x, y, z, intensity`` (metres), 16 bytes a point, no header.
    Ouster OS1-64: organised 64 x 2048 = 131,072 points in *column-major* order (point ``i`` is ring ``i % 64``,
    column ``i // 64``; ring 0 is the top beam); no-return points are kept with ``x = y = z = 0`` (53,364 of
    131,072 in the example; their PLY ``range`` is 0, but most still carry a small non-zero intensity, so filter
    with ``|xyz| > 0``, not on the whole row). Ouster intensity is the PLY intensity / 65535 (range about 0 to 0.012);
    Velodyne
    (``vel_cloud_node_kitti_bin``) intensity is raw 0..235 steps and has no zero points.
``NNNNNN.label`` (SemanticKITTI)
    uint32 little-endian per point; semantic class = ``v & 0xFFFF``, instance = ``v >> 16``.
``frameNNNNNN-<sec>_<msec>.ply`` (Ouster, ``os1_cloud_node_color_ply``)
    binary_little_endian PLY, ``element vertex N`` with properties ``x y z intensity`` (float), ``t`` (uint, ns
    since the scan start), ``reflectivity`` (ushort), ``ring`` (uchar), ``noise`` (ushort), ``range`` (uint, mm);
    29 bytes a vertex, same points and order as the ``.bin`` of the same index. The PLY names are the only file
    names that carry the LiDAR timestamps.
``frameNNNNNN-<sec>_<msec>.jpg`` / ``.png`` (camera image / label image)
    ``"frame%06d-%d_%s" % (index, stamp.secs, str(stamp.nsecs).zfill(9)[:3])``: ROS header seconds, then the
    milliseconds *truncated, never rounded*. The image index and the LiDAR index are different counters.
``camera_info.txt``
    one line ``"fx fy cx cy\\n"`` (pixels), written with ``"{} {} {} {}\\n".format(...)``.
``transforms.yaml`` (key ``os1_cloud_node-pylon_camera_node``)
    ``q: {w, x, y, z}`` (named keys), ``t: {x, y, z}`` (metres), block style. ``[R(q) | t]`` is the camera pose in the
    Ouster frame, i.e. **T_os1_cam**; project Ouster points with ``T_cam_os1 = inv(T_os1_cam)``.
``vel2os1.yaml`` (key ``vel2os1``)
    same layout; ``[R(q) | t]`` is **T_os1_vel**, used as written (``p_os1 = T_os1_vel @ p_vel``).
``calib.txt``
    SemanticKITTI keys ``P0: P1: P2: P3: Tr:``, 12 floats each (row-major 3x4); all identity in RELLIS-3D (do not use
    it for projection).
``poses.txt``
    one line per scan, 12 floats, the row-major 3x4 ``[R | t]`` (KITTI odometry style).
Split lists (``pt_train.lst`` ..., ``train.lst`` ...)
    two whitespace-separated relative paths per line (data file, label file).
"""

from __future__ import annotations

import math
import operator
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import yaml

from pipeline.core.geometry import make_transform, matrix_to_quaternion_xyzw, quaternion_xyzw_to_matrix
from pipeline.core.user_yaml import load_yaml, preview
from pipeline.errors import InputError

__all__ = [
    "FormatError",
    "TRANSFORMS_KEY",
    "VEL2OS1_KEY",
    "CALIB_KEYS",
    "RELLIS_IMAGE_SIZE",
    "RELLIS_CAMERA_INFO",
    "RELLIS_DISTORTION",
    "OUSTER_PLY_DTYPE",
    "read_bin",
    "write_bin",
    "read_label",
    "write_label",
    "read_camera_info_txt",
    "write_camera_info_txt",
    "read_transforms_yaml",
    "write_transforms_yaml",
    "read_vel2os1_yaml",
    "write_vel2os1_yaml",
    "read_calib_txt",
    "write_calib_txt",
    "read_poses_txt",
    "write_poses_txt",
    "read_split_list",
    "write_split_list",
    "image_file_name",
    "ply_file_name",
    "scan_file_name",
    "parse_stamped_name",
    "read_ouster_ply",
    "write_ouster_ply",
]

PathLike = str | os.PathLike

TRANSFORMS_KEY = "os1_cloud_node-pylon_camera_node"
VEL2OS1_KEY = "vel2os1"
CALIB_KEYS = ("P0", "P1", "P2", "P3", "Tr")

# Published facts about the RELLIS-3D camera (not in any per-sequence file except camera_info.txt):
RELLIS_IMAGE_SIZE = (1920, 1200)  #: width, height of pylon_camera_node images, pixels
RELLIS_CAMERA_INFO = (2813.643275, 2808.326079, 969.285772, 624.049972)  #: fx fy cx cy of the example sequence
RELLIS_DISTORTION = (-0.134313, -0.025905, 0.002181, 0.00084, 0.0)  #: plumb_bob k1 k2 p1 p2 k3 (utils/lidar2img)

#: one vertex of the Ouster PLY, in header order (29 bytes, packed, little endian)
OUSTER_PLY_DTYPE = np.dtype(
    [
        ("x", "<f4"),
        ("y", "<f4"),
        ("z", "<f4"),
        ("intensity", "<f4"),
        ("t", "<u4"),
        ("reflectivity", "<u2"),
        ("ring", "u1"),
        ("noise", "<u2"),
        ("range", "<u4"),
    ]
)
_PLY_TYPE_NAMES = {"<f4": "float", "<u4": "uint", "<u2": "ushort", "|u1": "uchar"}


class FormatError(InputError, ValueError):
    """A file does not have the expected format. The message is ``"<path>: <what was expected>"``."""

    def __init__(self, path: PathLike, message: str) -> None:
        self.path = os.fspath(path)
        super().__init__(f"{self.path}: {message}")


# ---------------------------------------------------------------------------------------------------- helpers
def _read_text(path: PathLike) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(path, f"expected a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise FormatError(path, f"cannot read the file ({exc.strerror})") from None


def _float_text(value: float) -> str:
    """Shortest round-trip text of a float that YAML 1.1 (PyYAML) also reads as a float (``1e-05`` -> ``1.0e-05``)."""
    text = repr(float(value))
    if "e" in text and "." not in text.split("e")[0]:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}.0e{exponent}"
    return text


def _parse_floats(path: PathLike, tokens: list[str], what: str) -> list[float]:
    values = []
    for token in tokens:
        try:
            value = float(token)
        except ValueError:
            raise FormatError(path, f"{what}: {token!r} is not a number") from None
        if not math.isfinite(value):
            raise FormatError(path, f"{what}: {token!r} is not a finite number")
        values.append(value)
    return values


# ---------------------------------------------------------------------------------------------------- .bin / .label
def read_bin(path: PathLike) -> np.ndarray:
    """KITTI-style LiDAR scan -> ``(N, 4)`` float32 ``x, y, z, intensity``."""
    try:
        size = os.path.getsize(path)
    except OSError as exc:
        raise FormatError(path, f"cannot read the scan ({exc.strerror})") from None
    if size % 16:
        raise FormatError(path, f"size {size} bytes is not a multiple of 16 (float32 x, y, z, intensity)")
    return np.fromfile(path, dtype="<f4").astype(np.float32, copy=False).reshape(-1, 4)


def write_bin(path: PathLike, points: np.ndarray) -> None:
    """Write ``(N, 4)`` points (x, y, z, intensity) as float32 little endian."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"write_bin: points must have shape (N, 4) (x, y, z, intensity), got {pts.shape}")
    np.ascontiguousarray(pts, dtype="<f4").tofile(path)


def read_label(path: PathLike) -> np.ndarray:
    """SemanticKITTI ``.label`` -> ``(N,)`` uint32 (class = ``v & 0xFFFF``, instance = ``v >> 16``)."""
    size = os.path.getsize(path)
    if size % 4:
        raise FormatError(path, f"size {size} bytes is not a multiple of 4 (uint32 label per point)")
    return np.fromfile(path, dtype="<u4").astype(np.uint32, copy=False)


def write_label(path: PathLike, labels: np.ndarray) -> None:
    """Write ``(N,)`` uint32 labels (use ``semantic | instance << 16``)."""
    lab = np.asarray(labels)
    if lab.ndim != 1 or not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(f"write_label: labels must be a 1-D integer array, got {lab.dtype} {lab.shape}")
    if lab.size and (lab.min() < 0 or lab.max() > 0xFFFFFFFF):
        raise ValueError("write_label: labels must fit in uint32")
    np.ascontiguousarray(lab, dtype="<u4").tofile(path)


# ---------------------------------------------------------------------------------------------------- camera_info.txt
def read_camera_info_txt(path: PathLike) -> tuple[float, float, float, float]:
    """``camera_info.txt`` -> ``(fx, fy, cx, cy)`` in pixels."""
    tokens = _read_text(path).split()
    if len(tokens) != 4:
        raise FormatError(path, f"expected 4 numbers 'fx fy cx cy', found {len(tokens)} fields")
    fx, fy, cx, cy = _parse_floats(path, tokens, "expected 4 numbers 'fx fy cx cy'")
    if fx <= 0 or fy <= 0:
        raise FormatError(path, f"expected positive focal lengths fx fy, got {fx} {fy}")
    return fx, fy, cx, cy


def write_camera_info_txt(path: PathLike, fx: float, fy: float, cx: float, cy: float) -> None:
    """Write ``"fx fy cx cy\\n"`` as the dataset's extract script did (shortest round-trip float text)."""
    Path(path).write_text(f"{float(fx)} {float(fy)} {float(cx)} {float(cy)}\n", encoding="utf-8")


# ---------------------------------------------------------------------------------------------------- transforms.yaml
def _yaml_number(path: PathLike, block: Mapping, key: str, dotted: str) -> float:
    if key not in block:
        raise FormatError(path, f"missing key '{dotted}.{key}'")
    value = block[key]
    number: float | None = None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        number = float(value)
    elif isinstance(value, str):  # YAML 1.1 reads e.g. "1e-05" (no dot) as a string
        try:
            number = float(value)
        except ValueError:
            number = None
    if number is None or not math.isfinite(number):
        raise FormatError(path, f"key '{dotted}.{key}' must be a finite number, got {preview(value)}")
    return number


def read_transforms_yaml(path: PathLike, key: str = TRANSFORMS_KEY) -> np.ndarray:
    """The 4x4 ``[R(q) | t]`` stored under ``key``, *as written* (T_os1_cam for transforms.yaml).

    The quaternion is normalised; its sign is irrelevant."""
    try:
        doc = load_yaml(_read_text(path))
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        expected = f"expected key '{key}' with q{{w,x,y,z}} and t{{x,y,z}}"
        raise FormatError(path, f"not valid YAML, {expected} ({detail})") from None
    if not isinstance(doc, dict):
        raise FormatError(path, f"expected a YAML mapping with key '{key}', got {type(doc).__name__}")
    if key not in doc:
        raise FormatError(path, f"missing key '{key}' (found {sorted(map(str, doc))})")
    block = doc[key]
    if not isinstance(block, dict):
        raise FormatError(path, f"key '{key}' must map to q and t, got {preview(block)}")
    parts = {}
    for sub, names in (("q", "wxyz"), ("t", "xyz")):
        dotted = f"{key}.{sub}"
        if sub not in block:
            raise FormatError(path, f"missing key '{dotted}'")
        if not isinstance(block[sub], dict):
            raise FormatError(path, f"key '{dotted}' must be a mapping of {', '.join(names)}, "
                                    f"got {preview(block[sub])}")
        parts[sub] = {n: _yaml_number(path, block[sub], n, dotted) for n in names}
    q = parts["q"]
    q_xyzw = np.array([q["x"], q["y"], q["z"], q["w"]])
    if np.linalg.norm(q_xyzw) < 1e-12:
        raise FormatError(path, f"key '{key}.q' is a zero quaternion, expected a rotation")
    t = parts["t"]
    return make_transform(quaternion_xyzw_to_matrix(q_xyzw), [t["x"], t["y"], t["z"]])


def write_transforms_yaml(path: PathLike, T: np.ndarray, key: str = TRANSFORMS_KEY) -> None:
    """Write the rigid 4x4 ``T`` under ``key`` in the dataset's style (q w,x,y,z then t x,y,z; full precision).

    The quaternion written has ``w >= 0`` (the real v1.1 file has ``w < 0``; both signs are the same rotation)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"write_transforms_yaml: T must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ValueError("write_transforms_yaml: T must be a rigid transform (rotation, translation, last row 0 0 0 1)")
    if not key or any(c in key for c in ":\n#{}[],") or key != key.strip():
        raise ValueError(f"write_transforms_yaml: unsupported YAML key {key!r}")
    x, y, z, w = matrix_to_quaternion_xyzw(R)
    tx, ty, tz = T[:3, 3]
    lines = [
        f"{key}:",
        "  q:",
        *(f"    {n}: {_float_text(v)}" for n, v in zip("wxyz", (w, x, y, z))),
        "  t:",
        *(f"    {n}: {_float_text(v)}" for n, v in zip("xyz", (tx, ty, tz))),
    ]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_vel2os1_yaml(path: PathLike) -> np.ndarray:
    """``vel2os1.yaml`` -> T_os1_vel (as written; ``p_os1 = T_os1_vel @ p_vel``)."""
    return read_transforms_yaml(path, key=VEL2OS1_KEY)


def write_vel2os1_yaml(path: PathLike, T_os1_vel: np.ndarray) -> None:
    """Write T_os1_vel as ``vel2os1.yaml``."""
    write_transforms_yaml(path, T_os1_vel, key=VEL2OS1_KEY)


# ---------------------------------------------------------------------------------------------------- calib / poses
def read_calib_txt(path: PathLike) -> dict[str, np.ndarray]:
    """``calib.txt`` -> ``{name: (3, 4) float64}`` for every ``NAME: 12 floats`` line (blank lines ignored)."""
    out: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(_read_text(path).splitlines(), start=1):
        if not line.strip():
            continue
        name, sep, rest = line.partition(":")
        name = name.strip()
        if not sep or not name or " " in name:
            raise FormatError(path, f"line {lineno}: expected 'NAME: 12 numbers', got {line.strip()[:60]!r}")
        tokens = rest.split()
        if len(tokens) != 12:
            raise FormatError(path, f"line {lineno} ({name}): expected 12 numbers (row-major 3x4), found {len(tokens)}")
        out[name] = np.array(_parse_floats(path, tokens, f"line {lineno} ({name})")).reshape(3, 4)
    return out


def write_calib_txt(path: PathLike, matrices: Mapping[str, np.ndarray] | None = None) -> None:
    """Write ``calib.txt``; by default RELLIS-3D's all-identity ``P0 P1 P2 P3 Tr`` (``[I | 0]`` each)."""
    if matrices is None:
        matrices = {k: np.eye(3, 4) for k in CALIB_KEYS}
    lines = []
    for name, M in matrices.items():
        M = np.asarray(M, dtype=np.float64)
        if M.shape != (3, 4):
            raise ValueError(f"write_calib_txt: {name} must be 3x4, got {M.shape}")
        if not name or any(c.isspace() or c == ":" for c in name):
            raise ValueError(f"write_calib_txt: bad key {name!r}")
        lines.append(f"{name}: " + " ".join(_float_text(v) for v in M.ravel()))
    Path(path).write_text("".join(line + "\n" for line in lines), encoding="utf-8")


def read_poses_txt(path: PathLike) -> np.ndarray:
    """``poses.txt`` -> ``(N, 4, 4)`` float64 (each line the row-major 3x4 ``[R | t]``; blank lines ignored)."""
    rows = []
    for lineno, line in enumerate(_read_text(path).splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != 12:
            raise FormatError(path, f"line {lineno}: expected 12 numbers (row-major 3x4 pose), found {len(tokens)}")
        rows.append(_parse_floats(path, tokens, f"line {lineno}"))
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        poses[:, :3, :] = np.array(rows).reshape(-1, 3, 4)
    return poses


def write_poses_txt(path: PathLike, poses: np.ndarray) -> None:
    """Write ``(N, 4, 4)`` (or ``(N, 3, 4)``) poses, one row-major 3x4 per line."""
    P = np.asarray(poses, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"write_poses_txt: poses must have shape (N, 4, 4) or (N, 3, 4), got {P.shape}")
    text = "".join(" ".join(_float_text(v) for v in M[:3].ravel()) + "\n" for M in P)
    Path(path).write_text(text, encoding="utf-8")


# ---------------------------------------------------------------------------------------------------- split lists
def read_split_list(path: PathLike) -> list[tuple[str, str]]:
    """Split list -> ``[(data_path, label_path), ...]`` (two whitespace-separated relative paths a line)."""
    pairs = []
    for lineno, line in enumerate(_read_text(path).splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != 2:
            raise FormatError(path, f"line {lineno}: expected 2 whitespace-separated paths, found {len(tokens)}")
        pairs.append((tokens[0], tokens[1]))
    return pairs


def write_split_list(path: PathLike, pairs: Iterable[tuple[str, str]]) -> None:
    """Write ``"data_path label_path\\n"`` per pair."""
    lines = []
    for pair in pairs:
        a, b = (os.fspath(p) for p in pair)
        for p in (a, b):
            if not p or any(c.isspace() for c in p):
                raise ValueError(f"write_split_list: path {p!r} is empty or contains whitespace")
        lines.append(f"{a} {b}\n")
    Path(path).write_text("".join(lines), encoding="utf-8")


# ---------------------------------------------------------------------------------------------------- file names
_STAMPED_RE = re.compile(r"^frame(\d{6,})-(\d+)_(\d{3})\.([A-Za-z0-9]+)$")


def _index_and_stamp(index: int, stamp_ns: int) -> tuple[int, int, int]:
    index = operator.index(index)
    stamp_ns = operator.index(stamp_ns)  # integers only: a float ns stamp has lost its ms digits already
    if index < 0 or stamp_ns < 0:
        raise ValueError(f"index and stamp_ns must be non-negative, got {index}, {stamp_ns}")
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return index, sec, nsec // 1_000_000


def image_file_name(index: int, stamp_ns: int, ext: str = "jpg") -> str:
    """``frame%06d-<sec>_<msec>.<ext>`` with milliseconds truncated, e.g. ``frame000104-1581624663_149.jpg``.

    Use ``ext="png"`` for the label images."""
    index, sec, msec = _index_and_stamp(index, stamp_ns)
    return f"frame{index:06d}-{sec}_{msec:03d}.{ext}"


def ply_file_name(index: int, stamp_ns: int) -> str:
    """Ouster PLY name ``frame%06d-<sec>_<msec>.ply`` (the index is the ``.bin`` index)."""
    return image_file_name(index, stamp_ns, ext="ply")


def scan_file_name(index: int, ext: str = "bin") -> str:
    """``%06d.bin`` (or ``.label`` with ``ext="label"``)."""
    index = operator.index(index)
    if index < 0:
        raise ValueError(f"index must be non-negative, got {index}")
    return f"{index:06d}.{ext}"


def parse_stamped_name(name: PathLike) -> tuple[int, int]:
    """``frameNNNNNN-<sec>_<msec>.<ext>`` (a path is fine) -> ``(index, stamp_ns)``, stamp at ms resolution."""
    base = os.path.basename(os.fspath(name))
    m = _STAMPED_RE.match(base)
    if not m:
        raise FormatError(name, "file name does not match 'frame<NNNNNN>-<sec>_<msec>.<ext>'")
    return int(m.group(1)), int(m.group(2)) * 1_000_000_000 + int(m.group(3)) * 1_000_000


# ---------------------------------------------------------------------------------------------------- Ouster PLY
def _ouster_ply_header(n: int) -> bytes:
    props = "".join(
        f"property {_PLY_TYPE_NAMES[OUSTER_PLY_DTYPE.fields[name][0].str]} {name}\n" for name in OUSTER_PLY_DTYPE.names
    )
    return f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n{props}end_header\n".encode("ascii")


def read_ouster_ply(path: PathLike) -> dict[str, np.ndarray]:
    """Ouster PLY -> dict of 1-D arrays ``x y z intensity`` (float32), ``t`` (uint32 ns), ``reflectivity`` (uint16),
    ``ring`` (uint8), ``noise`` (uint16), ``range`` (uint32 mm). Only the exact header of the release is accepted."""
    raw = Path(path).read_bytes()
    end = raw.find(b"end_header\n")
    m = re.match(rb"ply\nformat binary_little_endian 1\.0\nelement vertex (\d+)\n", raw[: max(end, 0) + 64])
    if end < 0 or m is None:
        raise FormatError(path, "expected a binary_little_endian PLY header with 'element vertex N' and 'end_header'")
    n = int(m.group(1))
    header = _ouster_ply_header(n)
    if raw[: end + len(b"end_header\n")] != header:
        raise FormatError(
            path,
            "PLY header differs from the Ouster layout 'x y z intensity float, t uint, reflectivity ushort, "
            "ring uchar, noise ushort, range uint'",
        )
    body = len(raw) - len(header)
    if body != n * OUSTER_PLY_DTYPE.itemsize:
        raise FormatError(
            path, f"expected {n} vertices x {OUSTER_PLY_DTYPE.itemsize} bytes after the header, found {body} bytes"
        )
    data = np.frombuffer(raw, dtype=OUSTER_PLY_DTYPE, count=n, offset=len(header))
    return {name: data[name].astype(data[name].dtype.newbyteorder("="), copy=True) for name in OUSTER_PLY_DTYPE.names}


def write_ouster_ply(
    path: PathLike,
    xyz: np.ndarray,
    intensity: np.ndarray,
    ring: np.ndarray,
    t_ns: np.ndarray,
    range_mm: np.ndarray,
    reflectivity: np.ndarray | None = None,
    noise: np.ndarray | None = None,
) -> None:
    """Write an Ouster PLY with the release's exact header. ``intensity`` is the raw PLY value (``.bin`` intensity
    x 65535); ``reflectivity`` and ``noise`` default to zeros. Integer fields must fit their types."""
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"write_ouster_ply: xyz must have shape (N, 3), got {xyz.shape}")
    n = xyz.shape[0]
    columns = {
        "intensity": intensity,
        "t": t_ns,
        "reflectivity": np.zeros(n, np.uint16) if reflectivity is None else reflectivity,
        "ring": ring,
        "noise": np.zeros(n, np.uint16) if noise is None else noise,
        "range": range_mm,
    }
    data = np.zeros(n, dtype=OUSTER_PLY_DTYPE)
    data["x"], data["y"], data["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    for name, values in columns.items():
        values = np.asarray(values)
        if values.shape != (n,):
            raise ValueError(f"write_ouster_ply: {name} must have shape ({n},), got {values.shape}")
        dtype = OUSTER_PLY_DTYPE.fields[name][0]
        if dtype.kind == "u":
            info = np.iinfo(dtype)
            if n and (not np.all(np.isfinite(values)) or values.min() < 0 or values.max() > info.max or
                      not np.array_equal(values, np.round(values))):
                raise ValueError(f"write_ouster_ply: {name} must be integers in [0, {info.max}]")
        data[name] = values
    with open(path, "wb") as f:
        f.write(_ouster_ply_header(n))
        f.write(data.tobytes())
