"""RELLIS-3D as users download it, for either LiDAR, into a :class:`~pipeline.data.frames.DatasetIndex`.

Layout read (``ROOT`` is the ``Rellis-3D`` folder, or a folder holding it; file formats in
:mod:`pipeline.io.rellis_files`)::

    ROOT/pt_train.lst pt_val.lst pt_test.lst        official LiDAR splits (optional, see below)
    ROOT/<seq>/pylon_camera_node/frameNNNNNN-<sec>_<msec>.jpg
    ROOT/<seq>/os1_cloud_node_kitti_bin/NNNNNN.bin  (lidar: os1)   or   vel_cloud_node_kitti_bin/NNNNNN.bin (vel)
    ROOT/<seq>/os1_cloud_node_color_ply/frameNNNNNN-<sec>_<msec>.ply   scan timestamps (names only are read)
    ROOT/<seq>/camera_info.txt  transforms.yaml  vel2os1.yaml (vel)

Ground truth per sequence, never the example's values: ``T_cam_os1 = inv(transforms.yaml)`` (the file holds the
camera's pose in the Ouster frame) and, for the Velodyne, ``T_cam_vel = T_cam_os1 @ vel2os1.yaml``. Intrinsics from
``camera_info.txt``; the plumb_bob distortion from the config (the dataset does not ship it).

Pairing: the image counter and the scan counter differ, so each image is paired with the scan nearest in time
(scan stamps from the Ouster PLY names; the Velodyne scans share the Ouster's counter) when within the tolerance.
Where a sequence has no PLY names, images and scans are paired by index, with a warning: that is only right where
the two counters happen to agree.

Splits: the official lists name Ouster scans (``<seq>/os1_cloud_node_kitti_bin/NNNNNN.bin ...``); a frame belongs to
the split that lists its scan index, and frames no list names are left out. A line is checked against the chosen
LiDAR's scan of its index (a tree with the Velodyne scans alone, as ``synth --lidar vel`` writes, uses the same
lists). Without the list files, whole sequences
are assigned to train/val/test by a seeded shuffle (70/15/15, at least one sequence for val and test where there are
three or more; with fewer, contiguous blocks of each sequence's frames), and a warning says so.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from pipeline.core.geometry import invert_transform
from pipeline.core.lidar_beams import VLP32C_ELEVATIONS_DEG
from pipeline.data.frames import SPLITS, DatasetIndex, FrameRef, SequenceCalibration, read_image
from pipeline.errors import InputError
from pipeline.io import rellis_files as rf

SCAN_DIRS = {"os1": "os1_cloud_node_kitti_bin", "vel": "vel_cloud_node_kitti_bin"}
PLY_DIR = "os1_cloud_node_color_ply"
IMAGE_DIR = "pylon_camera_node"
OS1_BEAMS = 64
FALLBACK_FRACTIONS = (0.7, 0.15, 0.15)


def find_root(root: Path) -> Path:
    """The folder holding the sequences: ``root`` itself or its ``Rellis-3D`` child."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: dataset root does not exist or is not a folder")
    if not _sequence_dirs(root) and (root / "Rellis-3D").is_dir():
        return root / "Rellis-3D"
    return root


def _sequence_dirs(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / IMAGE_DIR).is_dir())


def _stamped_files(folder: Path, pattern: str) -> dict[int, tuple[Path, int]]:
    found = {}
    for path in sorted(folder.glob(pattern)):
        index, stamp = rf.parse_stamped_name(path.name)
        found[index] = (path, stamp)
    return found


def _calibration(seq_dir: Path, lidar: str, distortion: tuple[float, ...], first_image: Path) -> SequenceCalibration:
    fx, fy, cx, cy = rf.read_camera_info_txt(seq_dir / "camera_info.txt")
    T_cam_os1 = invert_transform(rf.read_transforms_yaml(seq_dir / "transforms.yaml"))
    T_cam_lidar = T_cam_os1 @ rf.read_vel2os1_yaml(seq_dir / "vel2os1.yaml") if lidar == "vel" else T_cam_os1
    height, width = read_image(first_image).shape[:2]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return SequenceCalibration(seq_dir.name, K, np.asarray(distortion, dtype=np.float64), (width, height), T_cam_lidar)


def _pair(images: dict[int, tuple[Path, int]], scans: dict[int, Path], scan_stamps: dict[int, int] | None,
          tolerance_ns: int) -> list[tuple[int, int]]:
    """``(image index, scan index)`` pairs: nearest scan in time within the tolerance, each scan used once."""
    if scan_stamps is None:
        return [(i, i) for i in sorted(images) if i in scans]
    candidates = sorted(s for s in scans if s in scan_stamps)
    if not candidates:
        return []
    stamps = np.array([scan_stamps[s] for s in candidates], dtype=np.int64)
    best: dict[int, tuple[int, int]] = {}  # scan -> (|dt|, image)
    for image_index, (_, stamp) in sorted(images.items()):
        k = int(np.searchsorted(stamps, stamp))
        options = [j for j in (k - 1, k) if 0 <= j < len(stamps)]
        j = min(options, key=lambda j: abs(int(stamps[j]) - stamp))
        dt = abs(int(stamps[j]) - stamp)
        if dt <= tolerance_ns and (candidates[j] not in best or dt < best[candidates[j]][0]):
            best[candidates[j]] = (dt, image_index)
    return sorted((image, scan) for scan, (_, image) in best.items())


def _official_splits(root: Path, lidar: str,
                     on_problem: Callable[[str], None]) -> dict[tuple[str, int], str] | None:
    lists = {split: root / f"pt_{split}.lst" for split in SPLITS}
    if not any(p.is_file() for p in lists.values()):
        return None
    membership: dict[tuple[str, int], str] = {}
    for split, path in lists.items():
        if not path.is_file():
            on_problem(f"{path}: split list missing; no frames in {split}")
            continue
        for scan_path, _ in rf.read_split_list(path):
            parts = Path(scan_path).parts
            if len(parts) != 3 or not parts[2].endswith(".bin"):
                raise rf.FormatError(path, f"line {scan_path!r}: expected <seq>/<lidar folder>/NNNNNN.bin")
            scan = root / parts[0] / SCAN_DIRS[lidar] / parts[2]  # the chosen LiDAR's scan of the listed index
            if not scan.is_file():
                on_problem(f"{path}: names {scan_path}, whose {lidar} scan {scan.relative_to(root)} does not exist")
                continue
            membership[(parts[0], int(Path(parts[2]).stem))] = split
    return membership


def fallback_splits(sequences: list[str], pairs: dict[str, list[tuple[int, int]]], seed: int) -> tuple[dict, str]:
    """Splits without lists: whole sequences by a seeded shuffle (70/15/15, at least one for val and test) when there
    are 3 or more, else contiguous blocks of each; ``{(sequence, scan): split}`` and how it was split."""
    membership: dict[tuple[str, int], str] = {}
    if len(sequences) >= 3:
        order = list(np.random.default_rng(seed).permutation(sequences))
        n_val = max(1, int(round(FALLBACK_FRACTIONS[1] * len(order))))
        n_test = max(1, int(round(FALLBACK_FRACTIONS[2] * len(order))))
        groups = {"val": order[:n_val], "test": order[n_val : n_val + n_test], "train": order[n_val + n_test :]}
        for split, names in groups.items():
            for name in names:
                for _, scan in pairs[name]:
                    membership[(name, scan)] = split
        return membership, f"seeded by sequence (seed {seed})"
    for name in sequences:
        scans = [scan for _, scan in pairs[name]]
        n_train = int(round(FALLBACK_FRACTIONS[0] * len(scans)))
        n_val = int(round(FALLBACK_FRACTIONS[1] * len(scans)))
        for i, scan in enumerate(scans):
            membership[(name, scan)] = "train" if i < n_train else ("val" if i < n_train + n_val else "test")
    return membership, "contiguous blocks of each sequence (fewer than 3 sequences)"


def index_rellis3d(
    root: Path,
    lidar: str,
    distortion: tuple[float, ...],
    sequences: tuple[str, ...] = (),
    pair_tolerance_ms: float = 50.0,
    split_seed: int = 0,
    skip_errors: bool = False,
) -> DatasetIndex:
    """Index a RELLIS-3D tree. With ``skip_errors`` a sequence or split line that cannot be used is skipped and
    listed in ``skipped`` instead of raising."""
    if lidar not in SCAN_DIRS:
        raise InputError(f"dataset.lidar: RELLIS-3D has os1 and vel, got {lidar!r}")
    root = find_root(root)
    seq_dirs = _sequence_dirs(root)
    if not seq_dirs:
        raise InputError(
            f"{root}: no RELLIS-3D sequences found (expected <seq>/{IMAGE_DIR}/frameNNNNNN-<sec>_<msec>.jpg)"
        )
    if sequences:
        by_name = {p.name: p for p in seq_dirs}
        missing = [s for s in sequences if s not in by_name]
        if missing:
            raise InputError(
                f"dataset.sequences: {', '.join(missing)} not found under {root} (found: {', '.join(by_name)})"
            )
        seq_dirs = [by_name[s] for s in sequences]

    index = DatasetIndex("rellis3d", lidar, root, [], [], "timestamp", "official lists")

    def problem(message: str) -> None:
        if not skip_errors:
            raise InputError(message)
        index.skipped.append(message)

    pairs: dict[str, list[tuple[int, int]]] = {}
    files: dict[str, tuple[dict, dict, dict | None]] = {}
    tolerance_ns = int(pair_tolerance_ms * 1e6)
    for seq_dir in seq_dirs:
        try:
            images = _stamped_files(seq_dir / IMAGE_DIR, "frame*.[jp][pn]g")
            if not images:
                raise InputError(f"{seq_dir / IMAGE_DIR}: no camera images (expected frameNNNNNN-<sec>_<msec>.jpg)")
            calibration = _calibration(seq_dir, lidar, distortion, images[min(images)][0])
        except InputError as exc:
            problem(str(exc))
            continue
        scan_dir = seq_dir / SCAN_DIRS[lidar]
        scans = {int(p.stem): p for p in sorted(scan_dir.glob("*.bin")) if p.stem.isdigit()}
        if not scans:
            problem(f"{scan_dir}: no scans (expected NNNNNN.bin)")
            continue
        ply = _stamped_files(seq_dir / PLY_DIR, "frame*.ply") if (seq_dir / PLY_DIR).is_dir() else {}
        scan_stamps = {i: stamp for i, (_, stamp) in ply.items()} or None
        if scan_stamps is None:
            index.pairing = "index"
            index.warnings.append(f"{seq_dir.name}: no {PLY_DIR} names, so no scan timestamps; images and scans "
                                  "paired by index, which is only right where the two counters agree")
        seq_pairs = _pair(images, scans, scan_stamps, tolerance_ns)
        unpaired = len(images) - len(seq_pairs)
        if unpaired:
            index.warnings.append(f"{seq_dir.name}: {unpaired} of {len(images)} images have no scan within "
                                  f"{pair_tolerance_ms:g} ms and are left out")
        index.sequences.append(calibration)
        pairs[seq_dir.name] = seq_pairs
        files[seq_dir.name] = (images, scans, scan_stamps)

    membership = _official_splits(root, lidar, problem)
    if membership is None:
        membership, index.split_source = fallback_splits([s.name for s in index.sequences], pairs, split_seed)
        index.warnings.append(f"no pt_*.lst split lists under {root}; split {index.split_source}")
    unlisted = 0
    for calibration in index.sequences:
        images, scans, scan_stamps = files[calibration.name]
        for image_index, scan_index in pairs[calibration.name]:
            split = membership.get((calibration.name, scan_index))
            if split is None:
                unlisted += 1
                continue
            image_path, image_stamp = images[image_index]
            index.frames.append(FrameRef(
                sequence=calibration.name,
                image_path=image_path,
                scan_path=scans[scan_index],
                image_stamp_ns=image_stamp,
                scan_stamp_ns=scan_stamps.get(scan_index) if scan_stamps else None,
                splits=(split,),
                organised_beams=OS1_BEAMS if lidar == "os1" else 0,
                beam_elevations_deg=VLP32C_ELEVATIONS_DEG if lidar == "vel" else (),
            ))
    if unlisted:
        index.warnings.append(f"{unlisted} paired frames are in no split list and are left out")
    if not index.frames:
        raise InputError(f"{root}: no usable image-scan pairs found")
    return index
