"""Measurement: the refinement on real frames (a script, not a test; figures for docs/results.md).

KITTI (``kitti_object_vis`` training frames 0-2, whose calibration is trusted): each frame, and frames 1+2 (one
calibration) as a two-view drive, from ``--perturbations`` initial guesses drawn uniformly within +-2 deg and +-10 cm
per axis (seeded), with the 64-beam cloud cut to 32 and 16 rings (every 2nd / 4th ring; the ring of a point is the
count of azimuth wraps before it in the file's scan order). Prints the mean absolute error per axis before and
after, the share accepted by the held-out verdict, the accepted-worse count (accepted runs whose error on some axis
exceeds the guess's by more than 2 cm / 0.25 deg; also at 1 cm / 0.1 deg) and seconds per refinement.

RELLIS-3D (the example frame, Ouster and Velodyne, from the 2020 and the 2021 extrinsic, as a one-view drive): the
semantic label agreement of the initial guess, of the search's own result, and of what calibrate keeps.

    .venv/bin/python tests/benchmarks/eval_refine_real.py [--perturbations 4] [--realdata ../shared/realdata]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline.calibrate.axis_hold import correction_of, moved
from pipeline.calibrate.gate import decide_held_out, held_out_units, view_groups
from pipeline.calibrate.objective import drive_objective
from pipeline.calibrate.refine import refine_drive
from pipeline.config import CalibrateConfig

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))  # the real-frame readers of the tests

from tests.calibrate.real_drives import agreement, read_kitti_frame, read_real_frame  # noqa: E402


def refine_once(images, clouds, camera, T_initial, settings):
    objective = drive_objective(images, clouds, camera, settings.refine)
    groups = view_groups(images)
    units = held_out_units(groups, camera.width)[1]
    refinement = refine_drive(objective, units, T_initial, None, settings.refine, settings.max_axis_std_cm,
                              settings.max_axis_std_deg)
    gate = decide_held_out(objective.frame_scores, camera.width, groups, T_initial, refinement.T,
                           [(fold.test, fold.T) for fold in refinement.folds], settings.min_score_gain,
                           settings.min_score_t)
    return refinement, gate


def errors(T, T_true) -> np.ndarray:
    e = correction_of(T_true, T)
    return np.abs(np.r_[e[:3] * 100.0, np.rad2deg(e[3:])])


# an accepted run is worse on an axis where its error exceeds the guess's by this much (x y z cm, roll pitch yaw deg);
# the strict count uses the second, finer margin
WORSE_MARGIN = np.array([2.0, 2.0, 2.0, 0.25, 0.25, 0.25])
WORSE_MARGIN_STRICT = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])


def accepted_worse(before: np.ndarray, kept: np.ndarray, margin: np.ndarray) -> bool:
    """Whether a kept result is worse than its guess on some axis by more than ``margin`` (per-axis |errors|)."""
    return bool(np.any(kept > before + margin))


def kitti(realdata: Path, perturbations: int, settings: CalibrateConfig) -> None:
    rng = np.random.default_rng(16)
    frames = {i: read_kitti_frame(realdata, i) for i in range(3)}
    drives = {"frame 0": [0], "frame 1": [1], "frame 2": [2], "frames 1+2": [1, 2]}
    print("KITTI: mean |error| per axis (x y z cm, roll pitch yaw deg), accepted share, seconds per refinement")
    for rings in (64, 32, 16):
        for name, indices in drives.items():
            before, after, kept, accepted, worse, worse_strict, seconds = [], [], [], 0, 0, 0, []
            camera, T_true = frames[indices[0]][3], frames[indices[0]][4]
            images = [frames[i][0] for i in indices]
            clouds = [frames[i][1][frames[i][2] % (64 // rings) == 0] for i in indices]
            for _ in range(perturbations):
                delta = np.r_[rng.uniform(-0.10, 0.10, 3), np.deg2rad(rng.uniform(-2.0, 2.0, 3))]
                T0 = moved(T_true, delta)
                t0 = time.perf_counter()
                refinement, gate = refine_once(images, clouds, camera, T0, settings)
                seconds.append(time.perf_counter() - t0)
                before.append(errors(T0, T_true))
                after.append(errors(refinement.T, T_true))
                kept.append(errors(gate.T, T_true))
                accepted += gate.choice is not None
                if gate.choice is not None:
                    worse += accepted_worse(before[-1], kept[-1], WORSE_MARGIN)
                    worse_strict += accepted_worse(before[-1], kept[-1], WORSE_MARGIN_STRICT)
            print(f"{rings:2d} rings, {name:10s}: initial {np.round(np.mean(before, 0), 2).tolist()}  search "
                  f"{np.round(np.mean(after, 0), 2).tolist()}  kept {np.round(np.mean(kept, 0), 2).tolist()}  "
                  f"accepted {accepted}/{perturbations}  accepted-worse {worse} (at 1 cm / 0.1 deg: {worse_strict})  "
                  f"{np.mean(seconds):.1f} s", flush=True)


def rellis(realdata: Path, settings: CalibrateConfig) -> None:
    frame = read_real_frame(realdata)
    print("RELLIS-3D example frame, one view: label agreement initial -> search -> kept (accepted?)")
    for lidar in ("os1", "vel"):
        for initial in ("2020", "2021"):
            T0 = frame.T_cam[lidar, initial]
            refinement, gate = refine_once([frame.image] * 3, [frame.clouds[lidar]] * 3, frame.camera, T0, settings)
            print(f"{lidar} from {initial}: {agreement(frame, lidar, T0):.3f} -> "
                  f"{agreement(frame, lidar, refinement.T):.3f} -> {agreement(frame, lidar, gate.T):.3f} "
                  f"({'accepted' if gate.choice else 'rejected'}, held-out gain "
                  f"{gate.validation['held_out_gain']:+.4f}, t {gate.validation['held_out_t']:.1f})", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--perturbations", type=int, default=4)
    parser.add_argument("--realdata", type=Path, default=REPO.parent / "shared" / "realdata")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="calibrate.refine fields, e.g. silhouettes=sides")
    args = parser.parse_args()
    refine = CalibrateConfig().refine
    for item in args.set:
        key, value = item.split("=", 1)
        current = getattr(refine, key)
        refine = replace(refine, **{key: type(current)(value) if not isinstance(current, tuple) else
                                    tuple(float(v) for v in value.split(","))})
    settings = replace(CalibrateConfig(), refine=refine)
    rellis(args.realdata, settings)
    kitti(args.realdata, args.perturbations, settings)


if __name__ == "__main__":
    main()
