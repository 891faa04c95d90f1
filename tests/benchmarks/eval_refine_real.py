"""Measurement: ``calibpipe calibrate DRIVE --no-chain`` on real multi-view drives (a script, not a test; figures for
docs/results.md).

Each drive is imported with the real ``calibpipe import`` command into a temporary folder and read once with
``select_frames(drive, CalibrateConfig(), DriveOptions())`` (its ``/tf_static`` holds the source's own calibration, the
truth here). Then, in memory, what calibrate runs on it (``refine_on_drive`` of
``pipeline/calibrate/drive_refinement.py``, from the initial guess, no chain) runs from seeded guesses around the truth:
12 uniform within +-2 deg / +-10 cm per axis and 6 within +-3 deg / +-15 cm (``moved(T_true, delta)``; guess ``k`` is a
wide one where ``k % 3 == 2``, and ``--guesses N`` takes the first ``N``), on the clouds at their native beam count and
thinned to 32 and 16 beams (every 2nd / 4th ring, in memory after the selection). Printed per drive and beam count:
runs, accepted, kept (the guess kept), accepted-worse (an accepted run with a moved axis whose |error| grew by more than
max(0.25 deg, 2 sigma) on a turn or max(2 cm, 2 sigma) on an offset, sigma the reported standard deviation of that axis;
also at 0.1 deg / 1 cm without sigma), the mean |error| per axis of the guesses, of all runs (a kept run counts at its
guess) and of the accepted runs, the axes moved, the median reported sigma, and the seconds (the drive's, and per
refinement). Then the totals and a small table of published results on KITTI beside ours (a different task).

Drives (``--drive NAME``; names as below):

- ``claim 1-12``, ``claim 9-20``: views 1-12 and 9-20 of the 20 views of KITTI odometry sequence 00 in the CLAIM example
  (``claim/example_dataset/KITTI``: pcd/, img/, gt.json; PROVENANCE section 5), ``calibpipe import frames --calib
  gt.json --stamps`` with each view stamped at its KITTI frame number x 0.1036224 s (the views are about 185 frames,
  19.2 s of driving, apart: the view count follows the stamps). HDL-64E, 64 beams. Rings: the PCDs are in scan order, 64
  turns from the forward axis, each one laser (``tests/calibrate/lidar_rings.py``; checked in
  tests/calibrate/test_lidar_rings.py); ``--claim-rings elevation`` takes them from elevation instead, which agrees with
  the turns on only 54-100% of a cloud's points (97-100% of those in the camera's view): the cones of these clouds'
  lasers move with the azimuth, as in motion compensated clouds (the turns agree on every point of frame 556, where the
  car stood still).
- ``kitti-raw slow``: the 10 consecutive udacity_sfnd frames of a 2011-09-26 KITTI raw drive (section 6: about 0.17 m
  per frame, traffic passing) with that day's calibration (section 7), laid out as a raw drive by
  ``tests/data/importers/kitti_layout.raw_drive`` and imported with ``calibpipe import kitti-raw``. Rings: the
  ``.bin``'s scan order.
- ``rellis os1``, ``rellis vel``: the RELLIS-3D example frame (section 1: Ouster OS1-64 / Velodyne Ultra Puck 32) as a
  one-view drive of the one frame (selected with ``min_frames = 1``: calibrate wants 5 frames, and copies of one frame
  would only be scored 5 times over), imported with ``calibpipe import
  frames`` (which reads KITTI-style ``.bin`` scans and jpeg images) from a folder of links to the frame's ``.bin`` and
  ``.jpg`` and a ``--calib`` file of the 2021 extrinsic (``T_cam[lidar, "2021"]`` of tests/calibrate/real_drives.py, the
  truth) and RELLIS-3D's intrinsics. The Ouster ``.bin`` is organised, 2048 columns of 64 beams (its ring: the place in
  the column, as its PLY's ring field); its 53,364 no-return cells are (0, 0, 0) there (a ROS cloud holds NaN, which the
  importers drop), and they are dropped after the selection. The Velodyne's ring is its nearest datasheet elevation
  (every point lies within 0.01 deg of one). Also printed: the semantic label agreement
  (tests/calibrate/real_drives.agreement, the full labelled cloud) of the truth, the guesses and the results.
- ``kitti-object 0``, ``kitti-object 1``, ``kitti-object 2``, ``kitti-object 1+2`` (not in the default run): the
  kitti_object_vis training frames (section 3) with their calibration, imported with ``calibpipe import frames`` and
  stamped 10 s apart; one or two frames, fewer than calibrate's ``min_frames`` (5), so these alone are selected with
  ``min_frames = 1``. Rings: the ``.bin``'s scan order.

Runs go over ``--jobs`` processes (joblib, loky), each with one thread for OpenMP, BLAS, OpenCV and torch (``--jobs 1``:
in this process, its threads as they are; a refinement uses about one core either way, and two jobs were faster on two
cores: 41 s each side by side against 54 s alone on claim 1-12). The guesses are seeded per drive (guess k of a drive is
the same in every run and at every beam count), so a ``--drive`` run reproduces its rows of the full run.

Seconds per refinement, 2 jobs on this 2-core machine with nothing else running (docs/results.md, 2026-12-22, issue 31):
claim 6.5-7.1 (64 beams) and 4.4-4.7 (32 beams), kitti-raw slow 3.6-5.1 (32 and 64); at issue 29's speed, 2.5-5.3x
slower, the default run (5 drives, 14 rows of 18 runs, 252 refinements) took 30 min 26 s.

    .venv/bin/python tests/benchmarks/eval_refine_real.py              # the default drives (30 min in issue 29)
    .venv/bin/python tests/benchmarks/eval_refine_real.py --quick      # 2 guesses a drive, native beams (6 min)
    .venv/bin/python tests/benchmarks/eval_refine_real.py --drive "claim 1-12" --beams 64 --guesses 2
        [--jobs 2] [--realdata ../shared/realdata] [--set silhouettes=sides] [--claim-rings order|elevation]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed, parallel_config

from pipeline.calibrate.axis_hold import correction_of, moved
from pipeline.calibrate.drive_refinement import refine_on_drive
from pipeline.calibrate.selection import DriveSelection, select_frames
from pipeline.calibrate.user_inputs import DriveOptions
from pipeline.config import CalibrateConfig
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import make_transform, quaternion_xyzw_to_matrix, transform_points
from pipeline.core.lidar_beams import VLP32C_ELEVATIONS_DEG
from pipeline.io.pcd import read_pcd
from pipeline.io.rellis_files import read_bin

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))  # the real-frame readers of the tests

from tests.calibrate.lidar_rings import (  # noqa: E402
    elevation_rings,
    fit_lasers,
    fixed_table,
    organised_rings,
    scan_order_rings,
    thin,
)
from tests.calibrate.real_drives import (  # noqa: E402
    EXAMPLE,
    KITTI_TRAINING,
    RealFrame,
    agreement,
    read_kitti_frame,
    read_real_frame,
)
from tests.data.importers.kitti_layout import UDACITY, offset_transform, raw_calibration, raw_drive  # noqa: E402

CLAIM = Path("claim/example_dataset/KITTI")
KITTI_FRAME_S = 0.1036224  # KITTI's mean frame period, seconds (sequence 00's views are ~185 frames apart)
DEFAULT_DRIVES = ("claim 1-12", "claim 9-20", "kitti-raw slow", "rellis os1", "rellis vel")
OTHER_DRIVES = ("kitti-object 0", "kitti-object 1", "kitti-object 2", "kitti-object 1+2")
NARROW = (0.10, 2.0)  # +-m, +-deg per axis
WIDE = (0.15, 3.0)
GUESSES = 18  # 12 narrow, 6 wide: guess k is wide where k % 3 == 2
# an accepted run is worse on a moved axis where its |error| exceeds the guess's by max(margin, 2 sigma)
# (x y z cm, roll pitch yaw deg); the strict count: the finer margin, without sigma
WORSE_MARGIN = np.array([2.0, 2.0, 2.0, 0.25, 0.25, 0.25])
WORSE_MARGIN_STRICT = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])
AXES = "x y z roll pitch yaw"


# ---------------------------------------------------------------------------------------------------------------
# drives: import, select, rings


@dataclass
class Drive:
    name: str
    native: int  # beams
    images: list[np.ndarray]
    clouds: list[np.ndarray]  # (n_i, 3) the selection's clouds (the Ouster's without its no-return cells)
    rings: list[np.ndarray]  # (n_i,) the ring of each of their points
    times_ns: np.ndarray
    camera: PinholeCamera
    T_true: np.ndarray
    notes: list[str] = field(default_factory=list)
    rellis: tuple[RealFrame, str] | None = None  # the frame and LiDAR, for the label agreement


def _calibpipe() -> list[str]:
    script = Path(sys.executable).with_name("calibpipe")
    return [str(script)] if script.exists() else [sys.executable, "-m", "pipeline"]


def _import(args: list[str]) -> None:
    done = subprocess.run([*_calibpipe(), "-q", "import", *args], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"calibpipe import {' '.join(args)} failed ({done.returncode}):\n{done.stderr}")


def _select(path: Path, settings: CalibrateConfig | None = None) -> DriveSelection:
    return select_frames(path, settings or CalibrateConfig(), DriveOptions())


def _used_scans(selection: DriveSelection) -> np.ndarray:
    """The scan of each used frame, as its place on the cloud topic (the importer's frame order)."""
    return selection.pairs.scans[selection.used_pairs()]


def _selection_notes(selection: DriveSelection, frames: int) -> list[str]:
    notes = [f"selection: {len(selection.used)} of {frames} frames used ({len(selection.scan_stamps)} scans, "
             f"{len(selection.pairs)} paired, {selection.too_few_points} with too few points in view, "
             f"{selection.undecodable} images undecodable), read in {selection.read_s:.1f} s"]
    notes += [f"selection warning: {w}" for w in selection.warnings]
    return notes


def _order_note(selection: DriveSelection, sources: list[np.ndarray]) -> str:
    """Whether each used cloud is its source file's points in the file's order (float32, as stored)."""
    same = [np.array_equal(cloud.astype(np.float32), sources[int(k)].astype(np.float32))
            for cloud, k in zip(selection.clouds_xyz, _used_scans(selection))]
    if not all(same):
        raise SystemExit(f"{sum(not s for s in same)} selected clouds differ from their files: the rings would not "
                         "follow the points")
    return f"point order: each of the {len(same)} selected clouds is its file's points in the file's order"


def _truth_note(selection: DriveSelection, T_source: np.ndarray) -> str:
    delta = correction_of(T_source, selection.T_initial)
    return (f"truth: /tf_static equals the source's calibration to {np.abs(delta[:3]).max() * 1000:.1e} mm, "
            f"{np.rad2deg(np.abs(delta[3:]).max()):.1e} deg")


def _in_view(camera: PinholeCamera, T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    uv, z = camera.project(transform_points(T, xyz))
    return camera.in_view_mask(uv, z)


def _hdl64_table(realdata: Path):
    ref = read_bin(realdata / UDACITY / "velodyne_points" / "data" / "0000000000.bin")[:, :3].astype(np.float64)
    return fit_lasers(ref, scan_order_rings(ref))


def claim_drive(realdata: Path, tmp: Path, name: str, first: int, last: int, ring_method: str) -> Drive:
    source = realdata / CLAIM
    stems = sorted(p.stem for p in (source / "pcd").glob("*.pcd"))
    stamps = tmp / "claim_stamps.txt"
    stamps.write_text("".join(f"{int(stem) * KITTI_FRAME_S:.7f}\n" for stem in stems))
    out = tmp / f"claim_{first}-{last}.mcap"
    _import(["frames", str(source), "--calib", str(source / "gt.json"), "--stamps", str(stamps),
             "--frames", f"{first - 1}:{last}", "--out", str(out)])
    selection = _select(out)
    files = [read_pcd(source / "pcd" / f"{stem}.pcd").points for stem in stems[first - 1:last]]
    gt = json.loads((source / "gt.json").read_text())["extrinsics"]
    w, x, y, z = gt["rotation"]
    T_gt = make_transform(quaternion_xyzw_to_matrix(np.array([x, y, z, w]) / np.linalg.norm([w, x, y, z])),
                          np.array(gt["translation"]))
    notes = _selection_notes(selection, last - first + 1) + [_order_note(selection, files),
                                                             _truth_note(selection, T_gt)]
    clouds = [c.astype(np.float64) for c in selection.clouds_xyz]
    order = [scan_order_rings(c) for c in clouds]
    table = _hdl64_table(realdata)
    by_elevation = [elevation_rings(c, table, refits=0) for c in clouds]
    agree = [np.mean(a == b) for a, b in zip(order, by_elevation)]
    agree_view = [np.mean((a == b)[_in_view(selection.camera, selection.T_initial, c)])
                  for a, b, c in zip(order, by_elevation, clouds)]
    notes.append(f"rings from {'the scan order' if ring_method == 'order' else 'elevation'}; elevation rings equal "
                 f"the scan order on {min(agree):.1%}-{max(agree):.1%} of a cloud's points, "
                 f"{min(agree_view):.1%}-{max(agree_view):.1%} of those in view")
    return Drive(name, 64, selection.images, clouds, order if ring_method == "order" else by_elevation,
                 selection.used_scan_times_ns(), selection.camera, selection.T_initial, notes)


def kitti_raw_drive(realdata: Path, tmp: Path, name: str) -> Drive:
    folder = raw_drive(realdata, tmp / "kitti_raw")
    out = tmp / "kitti_raw.mcap"
    _import(["kitti-raw", str(folder), "--out", str(out)])
    selection = _select(out)
    files = [read_bin(realdata / UDACITY / "velodyne_points" / "data" / f"{k:010d}.bin")[:, :3] for k in range(10)]
    P, T_rect_velo = raw_calibration(realdata)
    T_source = offset_transform(np.linalg.solve(P[:, :3], P[:, 3])) @ T_rect_velo
    notes = _selection_notes(selection, 10) + [_order_note(selection, files), _truth_note(selection, T_source)]
    clouds = [c.astype(np.float64) for c in selection.clouds_xyz]
    return Drive(name, 64, selection.images, clouds, [scan_order_rings(c) for c in clouds],
                 selection.used_scan_times_ns(), selection.camera, selection.T_initial, notes)


def _frames_folder(folder: Path, clouds: list[Path], images: list[Path], calib: dict) -> Path:
    """``folder`` with velodyne/ and image/ links, frame k to ``clouds[k]`` and ``images[k]``, and ``calib.json``."""
    for sub in ("velodyne", "image"):
        (folder / sub).mkdir(parents=True)
    for k, (cloud, image) in enumerate(zip(clouds, images)):
        (folder / "velodyne" / f"{k:06d}.bin").symlink_to(cloud)
        (folder / "image" / f"{k:06d}{image.suffix}").symlink_to(image)
    (folder / "calib.json").write_text(json.dumps(calib))
    return folder


def _calib(T: np.ndarray, camera: PinholeCamera) -> dict:
    return {"T_cam_lidar": T.tolist(), "width": camera.width, "height": camera.height, "K": camera.K.tolist(),
            "D": camera.D.tolist()}


RELLIS_COPIES = 1  # one frame: copies add nothing but time (each is scored), so it is selected with min_frames = 1


def rellis_drive(realdata: Path, tmp: Path, name: str, lidar: str, frame: RealFrame) -> Drive:
    ex = realdata / "rellis3d" / EXAMPLE
    scan = ex / ("000104.bin" if lidar == "os1" else "vel000104.bin")
    T_true = frame.T_cam[lidar, "2021"]
    folder = _frames_folder(tmp / f"rellis_{lidar}", [scan] * RELLIS_COPIES,
                            [ex / "frame000104-1581624663_149.jpg"] * RELLIS_COPIES, _calib(T_true, frame.camera))
    out = tmp / f"rellis_{lidar}.mcap"
    _import(["frames", str(folder), "--calib", str(folder / "calib.json"), "--period", "0.1", "--out", str(out)])
    selection = _select(out, replace(CalibrateConfig(), min_frames=1))
    file_xyz = read_bin(scan)[:, :3]
    returns = file_xyz[np.any(file_xyz != 0, axis=1)]
    notes = _selection_notes(selection, RELLIS_COPIES) + [_order_note(selection, [returns] * RELLIS_COPIES),
                                                          _truth_note(selection, T_true)]
    clouds, rings = [], []
    for cloud in selection.clouds_xyz:
        cloud = cloud.astype(np.float64)
        if lidar == "os1":  # calibrate's selection leaves the no-return cells out: the ring of a return is its cell's
            ring = organised_rings(len(file_xyz), 64)[np.any(file_xyz != 0, axis=1)]
            assert len(ring) == len(cloud), "the selection's Ouster cloud is not the file's returns"
        else:
            ring = elevation_rings(cloud, fixed_table(VLP32C_ELEVATIONS_DEG), refits=0)
        clouds.append(cloud)
        rings.append(ring)
    if lidar == "os1":
        notes.append(f"{len(file_xyz) - len(clouds[0])} no-return (0, 0, 0) cells left out by the selection")
    return Drive(name, 64 if lidar == "os1" else 32, selection.images, clouds, rings, selection.used_scan_times_ns(),
                 selection.camera, selection.T_initial, notes, (frame, lidar))


def kitti_object_drive(realdata: Path, tmp: Path, name: str, indices: list[int]) -> Drive:
    base = realdata / KITTI_TRAINING
    _, _, _, camera, T_source = read_kitti_frame(realdata, indices[0])
    folder = _frames_folder(tmp / f"kitti_object_{'_'.join(map(str, indices))}",
                            [base / "velodyne" / f"{i:06d}.bin" for i in indices],
                            [base / "image_2" / f"{i:06d}.png" for i in indices], _calib(T_source, camera))
    out = folder.with_suffix(".mcap")
    _import(["frames", str(folder), "--calib", str(folder / "calib.json"), "--period", "10", "--out", str(out)])
    selection = _select(out, replace(CalibrateConfig(), min_frames=1))
    files = [read_bin(base / "velodyne" / f"{i:06d}.bin")[:, :3] for i in indices]
    notes = _selection_notes(selection, len(indices)) + [_order_note(selection, files),
                                                         _truth_note(selection, T_source)]
    clouds = [c.astype(np.float64) for c in selection.clouds_xyz]
    return Drive(name, 64, selection.images, clouds, [scan_order_rings(c) for c in clouds],
                 selection.used_scan_times_ns(), selection.camera, selection.T_initial, notes)


def build_drive(name: str, realdata: Path, tmp: Path, ring_method: str, rellis_frame: Callable[[], RealFrame]) -> Drive:
    if name == "claim 1-12":
        return claim_drive(realdata, tmp, name, 1, 12, ring_method)
    if name == "claim 9-20":
        return claim_drive(realdata, tmp, name, 9, 20, ring_method)
    if name == "kitti-raw slow":
        return kitti_raw_drive(realdata, tmp, name)
    if name in ("rellis os1", "rellis vel"):
        return rellis_drive(realdata, tmp, name, name.split()[1], rellis_frame())
    if name.startswith("kitti-object "):
        return kitti_object_drive(realdata, tmp, name, [int(i) for i in name.split()[1].split("+")])
    raise SystemExit(f"unknown drive {name!r} (expected one of: {', '.join(DEFAULT_DRIVES + OTHER_DRIVES)})")


# ---------------------------------------------------------------------------------------------------------------
# guesses and runs


def guess(name: str, k: int) -> np.ndarray:
    """``(6,)`` the ``k``-th guess's correction from the truth for drive ``name`` (m, rad): within +-10 cm / +-2 deg,
    or +-15 cm / +-3 deg where ``k % 3 == 2``; seeded by the drive's name and ``k`` alone."""
    metres, degrees = WIDE if k % 3 == 2 else NARROW
    rng = np.random.default_rng([zlib.crc32(name.encode()), k])
    return np.r_[rng.uniform(-metres, metres, 3), np.deg2rad(rng.uniform(-degrees, degrees, 3))]


def _one_thread() -> None:
    for key in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[key] = "1"
    import cv2
    cv2.setNumThreads(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def run_one(images, clouds, times_ns, camera, T_true, delta, settings, one_thread: bool) -> dict:
    """One refinement from ``moved(T_true, delta)``; what the benchmark reads of it (``one_thread``: in a worker
    process beside others)."""
    if one_thread:
        _one_thread()
    T0 = moved(T_true, delta)
    started = time.perf_counter()
    result = refine_on_drive(images, clouds, times_ns, camera, T0, None, settings)
    return {"T": result.T, "accepted": bool(result.accepted), "moved": np.asarray(result.moved_axes, dtype=bool),
            "std": np.asarray(result.std, dtype=np.float64), "warnings": list(result.warnings),
            "validation": dict(result.gate.validation), "seconds": time.perf_counter() - started, "T0": T0}


def abs_errors(T: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """``(6,)`` |error| per axis, x y z cm and roll pitch yaw deg."""
    e = correction_of(T_true, T)
    return np.abs(np.r_[e[:3] * 100.0, np.rad2deg(e[3:])])


def sigma_units(std: np.ndarray) -> np.ndarray:
    return np.r_[std[:3] * 100.0, np.rad2deg(std[3:])]


def worse(before: np.ndarray, after: np.ndarray, moved_axes: np.ndarray, sigma: np.ndarray, margin: np.ndarray,
          with_sigma: bool) -> bool:
    """Whether an accepted run is worse than its guess on a moved axis (the module docstring)."""
    allowed = np.maximum(margin, 2.0 * np.nan_to_num(sigma, nan=0.0)) if with_sigma else margin
    return bool(np.any(moved_axes & (after > before + allowed)))


def fmt(values) -> str:
    return "[" + " ".join(f"{v:5.2f}" for v in values) + "]"


@dataclass
class Row:
    drive: str
    beams: int
    runs: int
    accepted: int
    worse: int
    worse_strict: int
    before: np.ndarray  # (runs, 6)
    after: np.ndarray
    accepted_mask: np.ndarray
    determined: np.ndarray  # (runs, 6) bool: the axes moved in accepted runs
    covered: np.ndarray  # (runs, 6) bool: ... whose |error| is within the reported 2 sigma


def summarise(drive: Drive, beams: int, results: list[dict], wall_s: float, jobs: int) -> Row:
    before = np.array([abs_errors(r["T0"], drive.T_true) for r in results])
    after = np.array([abs_errors(r["T"], drive.T_true) for r in results])
    accepted = np.array([r["accepted"] for r in results])
    worse_n = worse_strict = 0
    for r, b, a in zip(results, before, after):
        if r["accepted"]:
            sigma = sigma_units(r["std"])
            worse_n += worse(b, a, r["moved"], sigma, WORSE_MARGIN, True)
            worse_strict += worse(b, a, r["moved"], sigma, WORSE_MARGIN_STRICT, False)
    n, k = len(results), int(accepted.sum())
    seconds = np.array([r["seconds"] for r in results])
    print(f"{drive.name}, {beams} beams: {n} runs, accepted {k}, kept {n - k}, accepted-worse {worse_n} (at 1 cm / "
          f"0.1 deg: {worse_strict}); {wall_s:.0f} s ({seconds.mean():.1f} s per refinement, "
          f"{jobs} job{'s' if jobs != 1 else ''})", flush=True)
    print(f"    mean |error| ({AXES}: cm, deg)  guesses {fmt(before.mean(0))}  all runs {fmt(after.mean(0))}  "
          f"accepted {fmt(after[accepted].mean(0)) if k else '-'}", flush=True)
    moved_axes = np.array([r["moved"] for r in results])
    sigmas = np.array([sigma_units(r["std"]) for r in results])
    moved_sigma = np.where(moved_axes & accepted[:, None], sigmas, np.nan)
    median_sigma = [np.nanmedian(col) if np.isfinite(col).any() else np.nan for col in moved_sigma.T]
    print(f"    axes moved in accepted runs {(moved_axes & accepted[:, None]).sum(0).tolist()}; reported sigma there "
          f"(median) {fmt(median_sigma)}", flush=True)
    determined = moved_axes & accepted[:, None]
    where = [after[determined[:, a], a].mean() if determined[:, a].any() else np.nan for a in range(6)]
    covered = (after <= 2.0 * np.nan_to_num(sigmas, nan=0.0)) & determined
    print(f"    determined (moved in an accepted run) {fmt(determined.mean(0) * 100)} % of runs; mean |error| there "
          f"{fmt(where)}; within the reported 2 sigma {int(covered.sum())} of {int(determined.sum())} moved axes",
          flush=True)
    if drive.rellis is not None:
        frame, lidar = drive.rellis
        guesses = np.array([agreement(frame, lidar, r["T0"]) for r in results])
        kept = np.array([agreement(frame, lidar, r["T"]) for r in results])
        accepted_part = (f"accepted {kept[accepted].mean():.3f} (their guesses {guesses[accepted].mean():.3f})" if k
                         else "none accepted")
        print(f"    label agreement: truth {agreement(frame, lidar, drive.T_true):.3f}, guesses {guesses.mean():.3f}, "
              f"results {kept.mean():.3f}, {accepted_part}", flush=True)
    kinds: dict[str, str] = {}  # the warnings told apart by their words (numbers left out), with a first example
    counted: Counter[str] = Counter()
    for r in results:
        run_kinds = set()
        for text in r["warnings"]:
            kind = re.sub(r"[-+]?\d+(\.\d+)?", "#", text)[:120]
            kinds.setdefault(kind, text)
            run_kinds.add(kind)
        counted.update(run_kinds)
    for kind, count in counted.most_common(4):
        text = kinds[kind]
        print(f"    warning ({count}/{n} runs), e.g.: {text[:230]}{'...' if len(text) > 230 else ''}", flush=True)
    return Row(drive.name, beams, n, k, worse_n, worse_strict, before, after, accepted, determined, covered)


ANCHORS = """Beside ours, not comparable: published learned models on KITTI that solve a different task, a single-shot
estimate from a 15 deg / 15 cm miscalibration, where ours refines from a 2-3 deg / 10-15 cm guess; mean |error| at
15 deg / 15 cm in the independent rerun of gitouni/ProjFusion (tables/calibration_table_kitti.md); none of them
reports a per-axis uncertainty:
    NativeCross                 1.09 cm   0.21 deg
    CalibDepth                  2.23 cm   0.42 deg
    LCCNet                      3.01 cm   0.80 deg
    CalibAnything              13.8  cm   9.44 deg
    koide3's direct method     98    cm   6.3  deg"""


def final_lines(rows: list[Row]) -> None:
    print(f"total accepted-worse: {sum(r.worse for r in rows)} of {sum(r.accepted for r in rows)} accepted runs "
          f"({sum(r.runs for r in rows)} runs; at 1 cm / 0.1 deg: {sum(r.worse_strict for r in rows)})", flush=True)
    claim = [r for r in rows if r.drive.startswith("claim") and r.beams == 64]
    if claim:
        runs, accepted = sum(r.runs for r in claim), sum(r.accepted for r in claim)
        after = np.concatenate([r.after for r in claim])
        before = np.concatenate([r.before for r in claim])
        mask = np.concatenate([r.accepted_mask for r in claim])
        print(f"KITTI claim, 64 beams ({', '.join(r.drive for r in claim)}): accepted {accepted}/{runs} "
              f"({accepted / runs:.0%}); mean |rotation error| roll pitch yaw deg: guesses {fmt(before[:, 3:].mean(0))}"
              f", all runs {fmt(after[:, 3:].mean(0))}, accepted {fmt(after[mask, 3:].mean(0)) if mask.any() else '-'}",
              flush=True)
        determined = np.concatenate([r.determined for r in claim])
        where = [after[determined[:, a], a].mean() if determined[:, a].any() else np.nan for a in range(3)]
        print(f"KITTI claim, 64 beams: offsets x y z determined on {fmt(determined[:, :3].mean(0) * 100)} % of runs, "
              f"mean |error| there {fmt(where)} cm", flush=True)
    moved = sum(int(r.determined.sum()) for r in rows)
    if moved:
        offsets_covered = sum(int(r.covered[:, :3].sum()) for r in rows)
        offsets_moved = sum(int(r.determined[:, :3].sum()) for r in rows)
        print(f"2 sigma coverage: {sum(int(r.covered.sum()) for r in rows)} of {moved} moved axes of accepted runs "
              f"({offsets_covered} of {offsets_moved} offsets)", flush=True)


def parse_settings(items: list[str]) -> CalibrateConfig:
    refine = CalibrateConfig().refine
    for item in items:
        key, value = item.split("=", 1)
        current = getattr(refine, key)
        if isinstance(current, bool):
            parsed = {"true": True, "false": False}[value.lower()]
        elif isinstance(current, tuple):
            parsed = tuple(float(v) for v in value.split(","))
        else:
            parsed = type(current)(value)
        refine = replace(refine, **{key: parsed})
    return replace(CalibrateConfig(), refine=refine)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 guesses a drive, native beams only (a few minutes)")
    parser.add_argument("--drive", action="append", default=[], metavar="NAME",
                        help=f"repeatable; default: {', '.join(DEFAULT_DRIVES)}; also {', '.join(OTHER_DRIVES)}")
    parser.add_argument("--beams", action="append", type=int, default=[], metavar="N",
                        help="repeatable; default: native, 32 and 16 (those a drive can be thinned to)")
    parser.add_argument("--guesses", type=int, default=None, help=f"guesses per drive and beam count ({GUESSES})")
    parser.add_argument("--jobs", type=int, default=2, help="parallel refinements (processes)")
    parser.add_argument("--realdata", type=Path, default=REPO.parent / "shared" / "realdata")
    parser.add_argument("--claim-rings", choices=("order", "elevation"), default="order",
                        help="the claim PCDs' rings from their scan order or from elevation")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="calibrate.refine fields, e.g. silhouettes=sides")
    args = parser.parse_args()
    settings = parse_settings(args.set)
    drives = args.drive or list(DEFAULT_DRIVES)
    guesses = args.guesses if args.guesses is not None else (2 if args.quick else GUESSES)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "pipeline"], cwd=REPO, capture_output=True,
                           text=True).stdout
    print(f"commit {head.strip()}{' (pipeline/ has uncommitted changes)' if dirty.strip() else ''}; drives "
          f"{', '.join(drives)}; {guesses} guesses; {args.jobs} jobs; refine settings {settings.refine}", flush=True)
    cache: dict[str, RealFrame] = {}

    def rellis_frame() -> RealFrame:
        if "frame" not in cache:
            cache["frame"] = read_real_frame(args.realdata)
        return cache["frame"]

    rows: list[Row] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="eval_refine_real_") as tmp, \
            parallel_config(backend="loky", n_jobs=args.jobs, inner_max_num_threads=1):
        pool = Parallel()
        for name in drives:
            drive_started = t0 = time.perf_counter()
            drive = build_drive(name, args.realdata, Path(tmp), args.claim_rings, rellis_frame)
            points = np.mean([len(c) for c in drive.clouds])
            print(f"\n{name}: {len(drive.images)} frames, {drive.native} beams, {points:.0f} points a cloud; built in "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
            for note in drive.notes:
                print(f"    {note}", flush=True)
            beam_counts = [drive.native] if args.quick and not args.beams else (args.beams or [drive.native, 32, 16])
            for beams in dict.fromkeys(b for b in beam_counts if b <= drive.native and drive.native % b == 0):
                clouds = [c[thin(r, drive.native, beams)] for c, r in zip(drive.clouds, drive.rings)]
                t0 = time.perf_counter()
                results = pool(delayed(run_one)(drive.images, clouds, drive.times_ns, drive.camera, drive.T_true,
                                                guess(name, k), settings, args.jobs > 1) for k in range(guesses))
                rows.append(summarise(drive, beams, results, time.perf_counter() - t0, args.jobs))
            print(f"{name}: {time.perf_counter() - drive_started:.0f} s in all", flush=True)
    print(f"\n{time.perf_counter() - started:.0f} s in all", flush=True)
    final_lines(rows)
    print(ANCHORS, flush=True)


if __name__ == "__main__":
    main()
