"""Benchmark: a calibrate batch on each backend (a script, not a test).

Renders ``--drives`` small synthetic drives (``--frames`` scans each, 192x120 jpeg camera, 32-beam Velodyne layout)
and the tiny config's two-range chain (seeded, untrained weights; the score gate on, the refinement off, so that a
drive is short and the backends' own cost shows). Then calibrates the batch:

- ``loky --jobs 1``: in this process, one drive after the other (the baseline: loky runs a one-job batch here);
- ``loky --jobs 2`` and ``dask`` (a local cluster of single-threaded worker processes, started inside the timing)
  with ``--jobs 1`` and ``--jobs 2``;

and prints, per row, the wall time, drives per second, the throughput ratio against the same backend at one job, and
the per-drive overhead (jobs x wall - baseline) / drives: the worker-seconds a drive costs beyond its time in this
process (pool or cluster start, transfers, imports), which on an idle machine is what the backend adds. Torch runs
one thread per drive everywhere.

    .venv/bin/python tests/benchmarks/bench_batch.py [--drives 40] [--frames 6]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

from pipeline.calibrate.batch import calibrate_batch
from pipeline.calibrate.user_inputs import DriveOptions
from pipeline.config import RefineConfig, SynthConfig, load_config
from pipeline.core.geometry import AXES
from pipeline.learn.model.lccnet import LCCNet
from pipeline.learn.model_file import model_contents
from pipeline.synth.drive import write_drive

REPO = Path(__file__).resolve().parents[2]
ALL_AXES_LEARNED = {"error": {axis: 0.0 for axis in AXES}, "baseline": {axis: 1.0 for axis in AXES}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", type=int, default=40)
    parser.add_argument("--frames", type=int, default=6)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = load_config(REPO / "configs" / "tiny.yaml")
    settings = replace(config.calibrate, min_frames=3, min_points_in_view=50, threads=1, device="cpu",
                       refine=RefineConfig(enabled=False))
    synth = SynthConfig(seed=5, drive_frames=args.frames, width=192, height=120, drive_lidar_layout="velodyne",
                        drive_image="jpeg")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i in range(args.drives):
            write_drive(tmp / "drives", i, synth, jobs=2)
        drives = sorted((tmp / "drives").glob("*.mcap"))
        models = []
        for i, stage in enumerate(config.stages):
            torch.manual_seed(i)
            models.append(tmp / f"{stage.name}.pt")
            torch.save(model_contents(LCCNet.from_config(config, load_rgb_weights=False), stage, "bench", config,
                                      ALL_AXES_LEARNED), models[-1])

        def batch(name: str, backend: str, jobs: int) -> float:
            started = time.perf_counter()
            summary = calibrate_batch(drives, tmp / name, models, replace(settings, backend=backend, jobs=jobs),
                                      DriveOptions())
            wall = time.perf_counter() - started
            if summary["succeeded"] != len(drives):
                raise SystemExit(f"{name}: {summary['failed']} drives failed: {summary['results']}")
            return wall

        baseline = batch("serial", "loky", 1)  # loky at one job runs the drives in this process
        n = len(drives)
        print(f"{n} drives of {args.frames} frames, chain {', '.join(s.name for s in config.stages)} at "
              f"{config.precompute.input_height}x{config.precompute.input_width}, refinement off, 1 torch thread")
        print(f"  {'loky --jobs 1 (here)':22s} {baseline:7.1f} s  {n / baseline:6.2f} drives/s")
        walls = {("loky", 1): baseline}
        for backend, jobs in (("loky", 2), ("dask", 1), ("dask", 2)):
            wall = walls[backend, jobs] = batch(f"{backend}-{jobs}", backend, jobs)
            ratio = f"x{walls[backend, 1] / wall:4.2f} vs 1 job" if (backend, 1) in walls and jobs > 1 else " " * 14
            print(f"  {backend + ' --jobs ' + str(jobs):22s} {wall:7.1f} s  {n / wall:6.2f} drives/s  {ratio}  "
                  f"overhead {(jobs * wall - baseline) / n * 1e3:6.0f} ms/drive")


if __name__ == "__main__":
    main()
