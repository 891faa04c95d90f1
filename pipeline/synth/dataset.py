"""Write the synthetic world to disk: a RELLIS-3D tree in the dataset's exact layout and formats, plus drives.

Layout written under ``out_dir`` (``<seq>`` = 00000, 00001, ...)::

    Rellis-3D/pt_train.lst, pt_val.lst, pt_test.lst     lines "<seq>/os1_cloud_node_kitti_bin/NNNNNN.bin
                                                        <seq>/os1_cloud_node_semantickitti_label_id/NNNNNN.label"
    Rellis-3D/<seq>/pylon_camera_node/frameNNNNNN-<sec>_<msec>.jpg        camera images (image counter)
    Rellis-3D/<seq>/pylon_camera_node_label_id/frameNNNNNN-<sec>_<msec>.png   per-pixel RELLIS class ids
    Rellis-3D/<seq>/os1_cloud_node_kitti_bin/NNNNNN.bin                  Ouster, organised 64x2048 (scan counter)
    Rellis-3D/<seq>/os1_cloud_node_semantickitti_label_id/NNNNNN.label   per-point class ids
    Rellis-3D/<seq>/os1_cloud_node_color_ply/frameNNNNNN-<sec>_<msec>.ply  the same scan, named by its timestamp
    Rellis-3D/<seq>/vel_cloud_node_kitti_bin/NNNNNN.bin                  Velodyne (same scan counter), no returns
    Rellis-3D/<seq>/vel_cloud_node_semantickitti_label_id/NNNNNN.label
    Rellis-3D/<seq>/camera_info.txt, transforms.yaml, vel2os1.yaml, calib.txt (identity), poses.txt
    drives/drive_NN.mcap, drives/drive_NN.truth.json                    see pipeline/synth/drive.py
    truth.json                                                          what the generator meant to write
    previews/<seq>.png                                                  first frame of a sequence, scans drawn on it

Timing, as in the real dataset: the LiDAR runs at 10 Hz and starts a few scans before the camera; the camera
frame of a scan is stamped 5-30 ms later and is occasionally dropped, so the image counter and the scan counter
are different sequences of numbers and a loader must pair by time (the Ouster PLY names carry the scan stamps).
Each scan and its image are rendered at the same vehicle pose (no motion between them), so the written extrinsic
is exact. Between frames the vehicle advances ``FRAME_SPACING_M`` (faster than a real vehicle would in 100 ms):
consecutive frames then see different object layouts, which is worth more for training than realism of speed.
Per frame the sensor height above the ground (``MOUNT_HEIGHT_M``) and the attitude vary, and the terrain slope
varies along the path, so the ground plane alone cannot give the extrinsic away.

Each sequence is its own scene (:func:`plan_sequence`). For many short sequences (``synth.compact_sequences``) the
scene spans only the road a sequence drives plus ``COMPACT_AHEAD_M`` of view ahead and the LiDAR leads the camera by
``COMPACT_LEAD_SCANS``, so a sequence costs about what it renders; ``synth.near_objects`` adds bushes, trees, rocks
and poles just beside the road (:class:`~pipeline.synth.scene.SceneParams` ``n_near``). Many sequences are rendered
in parallel one sequence per worker, few long ones a scan per worker (the bytes do not depend on it).

Splits (``synth.split``): ``frames`` cuts each sequence's paired scans into contiguous train/val/test blocks
(``SPLIT_FRACTIONS``), so test frames come from sequences trained on; ``sequences`` gives whole sequences to each
split (the first ones to train, then val, then test; at least one each), so test frames come from unseen scenes.
The lists name Ouster scan paths as RELLIS-3D's do, whichever LiDAR was written (the reader takes the index).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from joblib import Parallel, delayed

from pipeline.config import SynthConfig
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform, transform_points
from pipeline.core.overlay import draw_depth_overlay, side_by_side
from pipeline.errors import InputError
from pipeline.io import rellis_files as rf
from pipeline.synth.drive import write_drive
from pipeline.synth.rig import Rig, T_base_os1, rellis_camera, sample_rig
from pipeline.synth.scene import Scene, SceneParams, generate_scene
from pipeline.synth.sensors import LIDAR_MODELS, render_camera, scan_lidar

FRAME_SPACING_M = 4.0  # vehicle travel between consecutive scans of a dataset sequence
MOUNT_HEIGHT_M = (1.3, 2.3)  # per-frame Ouster height above the ground, uniform
ATTITUDE_JITTER_DEG = 2.0  # per-frame extra roll and pitch of the vehicle, uniform +-
LEAD_SCANS = (3, 9)  # scans recorded before the first camera frame, uniform integer [low, high)
COMPACT_LEAD_SCANS = (1, 3)  # the same with synth.compact_sequences
COMPACT_AHEAD_M = 50.0  # compact_sequences: path beyond the last scan's expected station (plus the object margin)
COMPACT_MARGIN_M = 30.0  # compact_sequences: objects this far before the path start and past its end
IMAGE_DROP_PROBABILITY = 0.05  # a scan without a camera frame
IMAGE_DELAY_MS = (5.0, 30.0)  # camera stamp minus scan stamp, uniform
SCAN_PERIOD_NS = 100_000_000  # 10 Hz
FIRST_STAMP_S = 1_581_624_000  # sequences start around the RELLIS-3D recording date (Feb 2020)
SPLIT_FRACTIONS = (0.7, 0.15, 0.15)  # train / val / test, contiguous blocks of each sequence's paired scans
JPEG_QUALITY = 95

OS1_DIRS = ("os1_cloud_node_kitti_bin", "os1_cloud_node_semantickitti_label_id", "os1_cloud_node_color_ply")
VEL_DIRS = ("vel_cloud_node_kitti_bin", "vel_cloud_node_semantickitti_label_id")
IMAGE_DIRS = ("pylon_camera_node", "pylon_camera_node_label_id")


@dataclass(frozen=True)
class Slot:
    """One scan time of a sequence, and the camera frame recorded with it (if any)."""

    scan_index: int
    scan_stamp_ns: int
    image_index: int | None
    image_stamp_ns: int | None
    T_world_os1: np.ndarray


@dataclass(frozen=True, eq=False)
class SequencePlan:
    """What one sequence renders: its scene, its rig, its camera and its scan times with their poses."""

    scene: Scene
    rig: Rig
    camera: PinholeCamera
    slots: list[Slot]


def scene_params(synth: SynthConfig) -> SceneParams:
    """The scene of one sequence of ``synth.frames`` camera frames: its path covers the frames driven."""
    frames = FRAME_SPACING_M * synth.frames * (1 + 2 * IMAGE_DROP_PROBABILITY)
    if synth.compact_sequences:
        lead = FRAME_SPACING_M * COMPACT_LEAD_SCANS[1]
        return SceneParams(path_length_m=10.0 + lead + frames + COMPACT_AHEAD_M, path_margin_m=COMPACT_MARGIN_M,
                           n_near=synth.near_objects)
    return SceneParams(path_length_m=20.0 + frames + 60.0, n_near=synth.near_objects)


def plan_sequence(synth: SynthConfig, seq_index: int) -> SequencePlan:
    """Sequence ``seq_index``'s scene, rig, camera and schedule, all drawn from its own seed."""
    rng = np.random.default_rng([synth.seed, 0, seq_index])
    scene = generate_scene(rng, scene_params(synth))
    rig = sample_rig(rng)
    camera = rellis_camera(synth.width, synth.height)
    lead = COMPACT_LEAD_SCANS if synth.compact_sequences else LEAD_SCANS
    return SequencePlan(scene, rig, camera, _schedule(rng, scene, synth.frames, seq_index, lead))


def _schedule(
    rng: np.random.Generator, scene: Scene, frames: int, seq_index: int, lead_scans: tuple[int, int]
) -> list[Slot]:
    lead = int(rng.integers(*lead_scans))
    t0 = (FIRST_STAMP_S + 3600 * seq_index) * 1_000_000_000 + int(rng.integers(0, 1_000_000_000))
    slots: list[Slot] = []
    images = 0
    scan = 0
    while images < frames:
        stamp = t0 + scan * SCAN_PERIOD_NS + int(rng.integers(-500_000, 500_000))
        has_image = scan >= lead and rng.uniform() >= IMAGE_DROP_PROBABILITY
        image_stamp = stamp + int(rng.uniform(*IMAGE_DELAY_MS) * 1e6) if has_image else None
        T_world_base = scene.sample_vehicle_pose(rng, station=10.0 + scan * FRAME_SPACING_M)
        tilt = np.deg2rad(rng.uniform(-ATTITUDE_JITTER_DEG, ATTITUDE_JITTER_DEG, 2))
        T_world_base = T_world_base @ make_transform(euler_xyz_to_matrix(tilt[0], tilt[1], 0.0), np.zeros(3))
        T_world_os1 = T_world_base @ T_base_os1(float(rng.uniform(*MOUNT_HEIGHT_M)))
        slots.append(Slot(scan, stamp, images if has_image else None, image_stamp, T_world_os1))
        images += int(has_image)
        scan += 1
    return slots


def _render_slot(
    seq_dir: Path, scene: Scene, rig: Rig, camera: PinholeCamera, rays: np.ndarray, slot: Slot,
    lidars: tuple[str, ...], seed: tuple[int, ...],
) -> None:
    """Render and write one scan (both LiDARs as configured) and its camera frame."""
    rng = np.random.default_rng(seed)
    name = rf.scan_file_name(slot.scan_index)
    label_name = rf.scan_file_name(slot.scan_index, ext="label")
    if "os1" in lidars:
        scan = scan_lidar(scene, LIDAR_MODELS["os1"], slot.T_world_os1, rng)
        rf.write_bin(seq_dir / OS1_DIRS[0] / name, scan.points)
        rf.write_label(seq_dir / OS1_DIRS[1] / label_name, scan.class_id.astype(np.uint32))
        rf.write_ouster_ply(
            seq_dir / OS1_DIRS[2] / rf.ply_file_name(slot.scan_index, slot.scan_stamp_ns),
            scan.points[:, :3], np.round(scan.points[:, 3] * 65535.0).astype(np.float32), scan.ring.astype(np.uint8),
            (scan.time_offset_s * 1e9).astype(np.uint32), np.round(scan.range_m * 1000.0).astype(np.uint32),
        )
    if "vel" in lidars:
        scan = scan_lidar(scene, LIDAR_MODELS["vel"], slot.T_world_os1 @ rig.T_os1_vel, rng)
        rf.write_bin(seq_dir / VEL_DIRS[0] / name, scan.points)
        rf.write_label(seq_dir / VEL_DIRS[1] / label_name, scan.class_id.astype(np.uint32))
    if slot.image_index is not None:
        render = render_camera(scene, rays, slot.T_world_os1 @ rig.T_os1_cam, rng)
        image_name = rf.image_file_name(slot.image_index, slot.image_stamp_ns)
        ok = cv2.imwrite(
            str(seq_dir / IMAGE_DIRS[0] / image_name), render.image_bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
        )
        ok &= cv2.imwrite(str(seq_dir / IMAGE_DIRS[1] / image_name.replace(".jpg", ".png")), render.class_id)
        if not ok:
            raise OSError(f"{seq_dir}: could not write frame {image_name}")


def write_sequence(root: Path, seq_index: int, synth: SynthConfig, jobs: int) -> dict:
    """Render one sequence into ``root/<seq>/``; returns its ground truth and pairs."""
    seq = f"{seq_index:05d}"
    seq_dir = root / seq
    lidars = ("os1", "vel") if synth.lidar == "both" else (synth.lidar,)
    plan = plan_sequence(synth, seq_index)
    scene, rig, camera, slots = plan.scene, plan.rig, plan.camera, plan.slots
    dirs = IMAGE_DIRS + (OS1_DIRS if "os1" in lidars else ()) + (VEL_DIRS if "vel" in lidars else ())
    for d in dirs:
        (seq_dir / d).mkdir(parents=True, exist_ok=True)
    rays = camera.pixel_grid_rays()
    Parallel(n_jobs=jobs)(
        delayed(_render_slot)(
            seq_dir, scene, rig, camera, rays, slot, lidars, (synth.seed, 0, seq_index, slot.scan_index)
        )
        for slot in slots
    )
    rf.write_camera_info_txt(seq_dir / "camera_info.txt", camera.fx, camera.fy, camera.cx, camera.cy)
    rf.write_transforms_yaml(seq_dir / "transforms.yaml", rig.T_os1_cam)
    rf.write_vel2os1_yaml(seq_dir / "vel2os1.yaml", rig.T_os1_vel)
    rf.write_calib_txt(seq_dir / "calib.txt")
    _write_preview(root.parent / "previews" / f"{seq}.png", seq_dir, camera, slots, lidars, rig)
    T_first = invert_transform(slots[0].T_world_os1)
    rf.write_poses_txt(seq_dir / "poses.txt", np.stack([T_first @ s.T_world_os1 for s in slots]))
    return {
        "sequence": seq,
        "T_cam_os1": rig.T_cam_os1.tolist(),
        "T_cam_vel": rig.T_cam_vel.tolist(),
        "K": camera.K.tolist(),
        "D": camera.D.tolist(),
        "image_size": [camera.width, camera.height],
        "scans": len(slots),
        "images": sum(s.image_index is not None for s in slots),
        "pairs": [[s.image_index, s.scan_index] for s in slots if s.image_index is not None],
    }


def _write_preview(path: Path, seq_dir: Path, camera: PinholeCamera, slots: list[Slot], lidars: tuple[str, ...],
                   rig: Rig) -> None:
    """The sequence's first camera frame with its scan drawn over it (coloured by depth) using the written
    calibration: a picture to check the world by eye."""
    slot = next(s for s in slots if s.image_index is not None)
    image = cv2.imread(str(seq_dir / IMAGE_DIRS[0] / rf.image_file_name(slot.image_index, slot.image_stamp_ns)))
    panels = []
    for lidar in lidars:
        points = rf.read_bin(seq_dir / f"{lidar}_cloud_node_kitti_bin" / rf.scan_file_name(slot.scan_index))
        T = rig.T_cam_os1 if lidar == "os1" else rig.T_cam_vel
        uv, z = camera.project(transform_points(T, points[np.any(points[:, :3] != 0, axis=1), :3].astype(np.float64)))
        panels.append(draw_depth_overlay(image, uv, z, max_depth_m=40.0, radius_px=max(1, camera.width // 640)))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), side_by_side(*panels, labels=lidars) if len(panels) == 2 else panels[0])


def sequence_splits(n_sequences: int) -> list[str]:
    """``synth.split: sequences``: the split of each of ``n_sequences`` (>= 3) sequences, in order; val and test get
    ``SPLIT_FRACTIONS`` of them rounded, at least one each, train the rest."""
    n_val = max(1, int(round(SPLIT_FRACTIONS[1] * n_sequences)))
    n_test = max(1, int(round(SPLIT_FRACTIONS[2] * n_sequences)))
    return ["train"] * (n_sequences - n_val - n_test) + ["val"] * n_val + ["test"] * n_test


def _frame_blocks(scans: list[int]) -> dict[str, list[int]]:
    """``synth.split: frames``: contiguous train/val/test blocks of one sequence's paired scans."""
    n_train = int(round(SPLIT_FRACTIONS[0] * len(scans)))
    n_val = int(round(SPLIT_FRACTIONS[1] * len(scans)))
    return {"train": scans[:n_train], "val": scans[n_train : n_train + n_val], "test": scans[n_train + n_val :]}


def _split_lists(sequences: list[dict], mode: Literal["frames", "sequences"]) -> dict[str, list[tuple[str, str]]]:
    splits: dict[str, list[tuple[str, str]]] = {"train": [], "val": [], "test": []}
    whole = sequence_splits(len(sequences)) if mode == "sequences" else None
    for i, seq in enumerate(sequences):
        scans = [scan for _, scan in seq["pairs"]]
        blocks = {whole[i]: scans} if whole is not None else _frame_blocks(scans)
        for split, block in blocks.items():
            for scan in block:
                splits[split].append(
                    (f"{seq['sequence']}/{OS1_DIRS[0]}/{rf.scan_file_name(scan)}",
                     f"{seq['sequence']}/{OS1_DIRS[1]}/{rf.scan_file_name(scan, ext='label')}")
                )
    return splits


def write_world(out_dir: Path, synth: SynthConfig, jobs: int) -> dict:
    """Write the whole synthetic world (dataset and drives) into ``out_dir``; returns a summary."""
    root = Path(out_dir) / "Rellis-3D"
    if synth.sequences >= 4 * jobs:  # many sequences: one per worker (scene generation and previews in parallel too)
        sequences = Parallel(n_jobs=jobs)(delayed(write_sequence)(root, i, synth, 1) for i in range(synth.sequences))
    else:  # few long ones: their scans in parallel
        sequences = [write_sequence(root, i, synth, jobs) for i in range(synth.sequences)]
    splits = _split_lists(sequences, synth.split)
    for split, pairs in splits.items():
        rf.write_split_list(root / f"pt_{split}.lst", pairs)
    drives = [write_drive(Path(out_dir) / "drives", d, synth, jobs) for d in range(synth.drives)]
    truth = {
        "conventions": "T_a_b maps points in frame b into frame a; quaternions x,y,z,w; metres",
        "sequences": sequences,
        "splits": {k: len(v) for k, v in splits.items()},
        "drives": drives,
    }
    with open(Path(out_dir) / "truth.json", "w") as f:
        json.dump(truth, f, indent=1)
    return {
        "sequences": len(sequences),
        "frames": sum(s["images"] for s in sequences),
        "scans": sum(s["scans"] for s in sequences),
        "splits": truth["splits"],
        "drives": len(drives),
    }


def default_jobs() -> int:
    """Worker processes for rendering: the CPU count, at most 4 (the output does not depend on it)."""
    return max(1, min(4, os.cpu_count() or 1))


def write_world_to_folder(out: Path, synth: SynthConfig, jobs: int) -> dict:
    """:func:`write_world` outside the cache (``calibpipe synth --out DIR``), through a sibling folder renamed into
    place when done: ``out`` must be new or an empty folder, and an interrupted run leaves it as it was."""
    out = out.resolve()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"--out {out}: exists and is not an empty folder; choose a new or empty folder")
    partial = out.with_name(f".{out.name}.partial-{os.getpid()}")
    try:
        partial.mkdir(parents=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot write there ({exc.strerror})") from None
    try:
        summary = write_world(partial, synth, jobs=jobs)
        if out.exists():
            out.rmdir()
        os.rename(partial, out)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return summary
