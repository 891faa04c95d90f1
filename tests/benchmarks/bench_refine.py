"""Benchmark: the refinement on a 12-frame 1920x1200 drive (issue 16's target: at most 60 s on the 2-core machine).

Renders one synthetic drive (1920x1200 jpeg camera, 32-beam Velodyne layout, 12 scans 6 m apart: distinct views,
initial guess up to 3 deg / 15 cm off per axis) and times, best of ``--repeat``, ``calibrate_drive`` without a chain
(``--no-chain``):

(a) the baseline: the drive read and paired only (``select_frames``: stamps, pairing, every cloud read and every
    image decoded), which any calibration does first;
(b) the whole calibration with the refinement: (a) plus the search, its folds, both curvatures, the held-out verdict,
    the overlays and the report.

It prints seconds for each, the ratio (b)/(a), the objective evaluations of (b), and the errors of the result
against the drive's truth (per axis, cm and degrees). With ``--drives N`` it does so for N drives with random
initial errors and prints the table of issue 16's targets: the share accepted, the accepted ones' errors, the 2-sigma
coverage of the searched axes, and the drives that ended farther from the truth than they started on some axis.

    .venv/bin/python tests/benchmarks/bench_refine.py [--repeat 1] [--seed 11] [--drives 20] [--set offset_levels=1]

``--set KEY=VALUE`` (repeatable) sets a ``calibrate.refine`` option, as in ``eval_refine_real.py``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from pipeline.calibrate.drive import calibrate_drive
from pipeline.calibrate.selection import select_frames
from pipeline.calibrate.truth import axis_errors
from pipeline.calibrate.user_inputs import DriveOptions
from pipeline.config import SynthConfig
from pipeline.core.geometry import AXES
from pipeline.synth.drive import write_drive

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the real-data benchmark's option parser
from tests.benchmarks.eval_refine_real import parse_settings  # noqa: E402


def best_of(repeat: int, run) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - t0)
    return min(times), result


def drive_row(truth: dict, report: dict) -> dict:
    """One drive's figures: errors before and after (per axis), acceptance, searched axes and 2-sigma coverage."""
    T_true = np.array(truth["T_cam_lidar"]["matrix"])
    before = axis_errors(np.array(truth["T_cam_lidar_initial"]["matrix"]), T_true)
    after = axis_errors(np.array(report["result"]["T_cam_lidar"]), T_true)
    u = report["uncertainty"]
    std = np.array([np.nan if v is None else v for v in u["spread_translation_cm"] + u["spread_rotation_deg"]])
    return {"before": np.abs(before["translation_cm"] + before["rotation_deg"]),
            "after": np.abs(after["translation_cm"] + after["rotation_deg"]),
            "accepted": report["quality"]["accepted"],
            "searched": np.array([axis in report["refinement"]["searched_axes"] for axis in AXES]), "std": std}


def summary(rows: list[dict]) -> None:
    """The table of issue 16's synthetic targets."""
    accepted = [r for r in rows if r["accepted"]]
    print(f"accepted {len(accepted)}/{len(rows)} (target >= 80 %)")
    if accepted:
        after = np.array([r["after"] for r in accepted])
        searched = np.array([r["searched"] for r in accepted])
        print("accepted, mean |error| x y z cm, roll pitch yaw deg:", np.round(after.mean(0), 3).tolist())
        rot_ok = (after[:, 3:] <= 0.1).all(axis=1)
        print(f"  within 0.1 deg on every rotation axis: {int(rot_ok.sum())}/{len(accepted)}")
        t_ok = [(r["after"][:3][r["searched"][:3]] <= 2.0).all() for r in accepted]
        print(f"  within 2 cm on every searched offset: {int(np.sum(t_ok))}/{len(accepted)} (offsets searched on "
              f"{int(searched[:, :3].any(axis=1).sum())})")
        covered = [r["after"][i] <= 2 * r["std"][i] for r in accepted for i in range(6)
                   if r["searched"][i] and np.isfinite(r["std"][i])]
        print(f"  2-sigma covers {int(np.sum(covered))}/{len(covered)} of the searched axes' true errors "
              "(target >= 80 %)")
    worse = [int(i) for i, r in enumerate(rows) if (r["after"] > r["before"] + 1e-6).any()]
    print(f"drives farther from the truth than their initial guess on some axis: {worse} (target: none)")
    turned = [int(i) for i, r in enumerate(rows) if (r["after"][3:] > r["before"][3:] + 1e-6).any()]
    longer = [int(i) for i, r in enumerate(rows)
              if np.linalg.norm(r["after"][:3]) > np.linalg.norm(r["before"][:3]) + 1e-6]
    print(f"  ... on a rotation axis: {turned}; with a longer offset error: {longer} (an offset not searched changes "
          "per axis only as the turn rotates its error vector)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--drives", type=int, default=1, help="drives for the accuracy table (the first is timed)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a calibrate.refine option (repeatable), e.g. offset_levels=1")
    args = parser.parse_args()
    torch.set_num_threads(1)
    synth = SynthConfig(seed=args.seed, drive_frames=12, drive_frame_spacing_m=6.0)
    settings = replace(parse_settings(args.set), device="cpu")
    print(f"refine settings {settings.refine}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for index in range(args.drives):
            t0 = time.perf_counter()
            truth = write_drive(tmp, index, synth, jobs=2)
            render_s = time.perf_counter() - t0
            drive = tmp / f"drive_{index:02d}.mcap"
            repeat = args.repeat if index == 0 else 1
            read_s, _ = best_of(repeat, lambda: select_frames(drive, settings, DriveOptions()))
            total_s, report = best_of(repeat, lambda: calibrate_drive(
                drive, tmp / f"report_{index:02d}.json", None, settings, DriveOptions(), torch.device("cpu")))
            rows.append(drive_row(truth, report))
            r = rows[-1]
            print(f"drive {index:2d}: rendered {render_s:.1f} s, read {read_s:.2f} s, calibrate {total_s:.2f} s "
                  f"({total_s / read_s:.1f} x read; target <= 60 s), refine {report['runtime_s']['refine']:.2f} s, "
                  f"{report['refinement']['evaluations']} evaluations; "
                  f"{'accepted' if r['accepted'] else 'rejected'}; |error| initial "
                  f"{np.round(r['before'], 2).tolist()} result {np.round(r['after'], 2).tolist()}", flush=True)
    summary(rows)


if __name__ == "__main__":
    main()
