"""KITTI odometry (the dataset LCCNet was built on) into a :class:`~pipeline.data.frames.DatasetIndex`.

Layout read (``ROOT`` holds ``sequences/``)::

    ROOT/sequences/NN/image_2/NNNNNN.png     left colour camera (rectified, so no distortion)
    ROOT/sequences/NN/velodyne/NNNNNN.bin    HDL-64E scans, float32 x y z reflectance (no ring)
    ROOT/sequences/NN/calib.txt              P0..P3 (3x4 projections), Tr (3x4: velodyne -> rectified camera 0)
    ROOT/sequences/NN/times.txt              optional: one time in seconds per frame

Calibration as pykitti (and so LCCNet) derive it: ``K = P2[:3, :3]`` and ``T_cam2_velo = T2 @ Tr`` where ``T2`` is the
identity with ``T2[0, 3] = P2[0, 3] / P2[0, 0]`` (camera 2's baseline along x; KITTI's tiny y and z terms in P2 are
ignored, as there). Images and scans share the frame number, so pairing is by index. The LCCNet split: sequence 00
for validation and for test, every other sequence for training; ``dataset.sequences`` selects sequences.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.data.frames import DatasetIndex, FrameRef, SequenceCalibration
from pipeline.errors import InputError
from pipeline.io.rellis_files import FormatError, read_calib_txt

VALIDATION_SEQUENCE = "00"


def kitti_calibration(calib_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(K_cam2, T_cam2_velo)`` from an odometry ``calib.txt``."""
    matrices = read_calib_txt(calib_path)
    if "P2" not in matrices or "Tr" not in matrices:
        raise FormatError(calib_path, f"expected keys P2 and Tr, found {', '.join(matrices) or 'none'}")
    P2, Tr = matrices["P2"], matrices["Tr"]
    T2 = np.eye(4)
    T2[0, 3] = P2[0, 3] / P2[0, 0]
    return P2[:3, :3].copy(), T2 @ np.vstack([Tr, [0.0, 0.0, 0.0, 1.0]])


def png_size(path: Path) -> tuple[int, int]:
    """``(width, height)`` from a PNG header, without decoding the image."""
    with open(path, "rb") as f:
        header = f.read(24)
    if len(header) < 24 or header[:8] != b"\x89PNG\r\n\x1a\n":
        raise FormatError(path, "not a PNG file")
    return int.from_bytes(header[16:20], "big"), int.from_bytes(header[20:24], "big")


def _times(path: Path) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        return np.loadtxt(path, dtype=np.float64, ndmin=1)
    except ValueError as exc:
        raise FormatError(path, f"expected one time in seconds per line ({exc})") from None


def index_kitti_odometry(root: Path, sequences: tuple[str, ...] = ()) -> DatasetIndex:
    root = Path(root)
    seq_root = root / "sequences"
    if not seq_root.is_dir():
        raise InputError(f"{root}: no sequences/ folder (expected sequences/NN/{{image_2,velodyne,calib.txt}})")
    found = sorted(p.name for p in seq_root.iterdir() if (p / "image_2").is_dir() and (p / "velodyne").is_dir())
    if not found:
        raise InputError(f"{seq_root}: no sequences with image_2/ and velodyne/")
    missing = [s for s in sequences if s not in found]
    if missing:
        raise InputError(
            f"dataset.sequences: {', '.join(missing)} not found under {seq_root} (found: {', '.join(found)})"
        )
    index = DatasetIndex("kitti_odometry", "hdl64", root, [], [], "index", "LCCNet (sequence 00 for val and test)")
    for name in sequences or found:
        seq_dir = seq_root / name
        K, T_cam_velo = kitti_calibration(seq_dir / "calib.txt")
        images = {int(p.stem): p for p in sorted((seq_dir / "image_2").glob("*.png")) if p.stem.isdigit()}
        scans = {int(p.stem): p for p in sorted((seq_dir / "velodyne").glob("*.bin")) if p.stem.isdigit()}
        common = sorted(images.keys() & scans.keys())
        if not common:
            raise InputError(f"{seq_dir}: no frame has both image_2/NNNNNN.png and velodyne/NNNNNN.bin")
        if len(common) < max(len(images), len(scans)):
            index.warnings.append(
                f"{name}: {max(len(images), len(scans)) - len(common)} frames lack an image or a scan"
            )
        sizes = np.array([png_size(images[i]) for i in common])
        bound = (
            sizes.max(axis=0) if index.max_image_size is None else np.maximum(sizes.max(axis=0), index.max_image_size)
        )
        index.max_image_size = (int(bound[0]), int(bound[1]))
        index.sequences.append(
            SequenceCalibration(name, K, np.zeros(5), (int(sizes[0, 0]), int(sizes[0, 1])), T_cam_velo)
        )
        times = _times(seq_dir / "times.txt")
        splits = ("val", "test") if name == VALIDATION_SEQUENCE else ("train",)
        for i in common:
            stamp = int(round(times[i] * 1e9)) if times is not None and i < len(times) else None
            index.frames.append(FrameRef(name, images[i], scans[i], stamp, stamp, splits))
    return index
