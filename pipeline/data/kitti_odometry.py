"""KITTI odometry (the dataset LCCNet was built on) into a :class:`~pipeline.data.frames.DatasetIndex`.

Layout read (``ROOT`` holds ``sequences/``)::

    ROOT/sequences/NN/image_2/NNNNNN.png     left colour camera (rectified, so no distortion)
    ROOT/sequences/NN/velodyne/NNNNNN.bin    HDL-64E scans, float32 x y z reflectance (no ring)
    ROOT/sequences/NN/calib.txt              P0..P3 (3x4 projections), Tr (3x4: velodyne -> rectified camera 0)
    ROOT/sequences/NN/times.txt              optional: one time in seconds per frame

Calibration (:func:`kitti_calibration`): ``K = P2[:, :3]`` and ``T_cam2_velo = [I | K^-1 P2[:, 3]] @ Tr``, the exact
optical centre of rectified camera 2 (:func:`pipeline.io.kitti_files.rectified_extrinsic`), so that ``K`` and
``T_cam2_velo`` project onto the pixels of ``P2 @ Tr`` (pykitti, and so LCCNet, take only ``P2[0, 3] / P2[0, 0]``
along x: 2-4 mm off). Images and scans share the frame number, so pairing is by index. The LCCNet split: sequence 00
for validation and for test, every other sequence for training; ``dataset.sequences`` selects sequences.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.data.frames import DatasetIndex, FrameRef, SequenceCalibration
from pipeline.errors import InputError
from pipeline.io.kitti_files import png_size, read_odometry_projection, read_odometry_times, rectified_extrinsic
from pipeline.io.rellis_files import FormatError

VALIDATION_SEQUENCE = "00"


def kitti_calibration(calib_path: Path, camera: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``(K, T_cam_velo)`` of rectified camera ``camera`` (2: the left colour one) from an odometry ``calib.txt``."""
    P, Tr = read_odometry_projection(calib_path, camera)
    try:
        return P[:, :3].copy(), rectified_extrinsic(P, Tr)
    except ValueError as exc:
        raise FormatError(calib_path, f"P{camera} and Tr give no extrinsic: {exc}") from None


def _times(path: Path) -> np.ndarray | None:
    """``times.txt`` in integer nanoseconds since the sequence start (None when the file is absent)."""
    return read_odometry_times(path) if path.is_file() else None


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
            stamp = int(times[i]) if times is not None and i < len(times) else None
            index.frames.append(FrameRef(name, images[i], scans[i], stamp, stamp, splits))
    return index
