"""Benchmark: ``calibpipe calibrate`` throughput on the tiny configuration (a script, not a test).

Renders one synthetic drive at the tiny config's size (384x240 jpeg camera, 32-beam Velodyne layout, ``--frames``
scans) and builds the tiny config's two-range chain (width 0.25, input 96x160; seeded, untrained weights: the work
per frame does not depend on what the weights learned). Then times, best of ``--repeat``:

(a) mcap's raw ``iter_messages`` over the drive's cloud and image topics (read + decompress only), for scale;
(b) reading and pairing only: stamps of both topics, nearest-stamp pairing, every paired cloud read and every image
    decoded, as calibrate does it before estimating;
(c) the whole ``calibrate_drive``: (b) plus the chain on every frame, the robust mean, the score gate and the
    overlays and report; with its own breakdown (read / estimate / score).

and prints frames per second for each and the ratios (b)/(a) and (c)/(b).

    .venv/bin/python tests/benchmarks/bench_calibrate.py [--frames 24] [--repeat 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from mcap.reader import make_reader

from pipeline.calibrate.chain import ModelChain
from pipeline.calibrate.drive import calibrate_drive
from pipeline.calibrate.user_inputs import DriveOptions
from pipeline.config import load_config
from pipeline.core.geometry import AXES
from pipeline.data.pairing import pair_nearest
from pipeline.io.mcap_reader import DriveReader
from pipeline.learn.model.lccnet import LCCNet
from pipeline.learn.model_file import load_model, model_contents
from pipeline.synth.drive import write_drive

REPO = Path(__file__).resolve().parents[2]
# untrained models with validation figures that let them move every axis: the benchmark times the whole path
ALL_AXES_LEARNED = {"error": {axis: 0.0 for axis in AXES}, "baseline": {axis: 1.0 for axis in AXES}}


def best_of(repeat: int, run) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = load_config(REPO / "configs" / "tiny.yaml", [f"synth.drive_frames={args.frames}"])
    settings = config.calibrate
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_drive(tmp, 0, config.synth, jobs=2)
        drive = tmp / "drive_00.mcap"
        models = []
        for i, stage in enumerate(config.stages):
            torch.manual_seed(i)
            path = tmp / f"{stage.name}.pt"
            torch.save(model_contents(LCCNet.from_config(config, load_rgb_weights=False), stage, "bench", config,
                                  ALL_AXES_LEARNED), path)
            models.append(load_model(path, torch.device("cpu")))
        chain = ModelChain(models, settings.min_axis_gain)

        def raw() -> None:
            with open(drive, "rb") as f:
                for _ in make_reader(f).iter_messages(
                    topics=["/velodyne_points", "/pylon_camera_node/image_raw/compressed"]
                ):
                    pass

        def read_and_pair() -> None:
            with DriveReader(drive) as reader:
                clouds = reader.topic_for("cloud")
                images = reader.topic_for("image")
                scans, frames = reader.stamps(clouds), reader.stamps(images)
                pairs = pair_nearest(np.array([s.stamp_ns for s in scans]), np.array([s.log_time_ns for s in scans]),
                                     np.array([s.stamp_ns for s in frames]), np.array([s.log_time_ns for s in frames]),
                                     int(settings.pair_tolerance_ms * 1e6), [])
                for _ in reader.clouds(clouds, pairs.scans.tolist()):
                    pass
                for _ in reader.images(images, sorted(set(pairs.images.tolist()))):
                    pass

        reports = []

        def whole() -> None:
            reports.append(
                calibrate_drive(drive, tmp / "report.json", chain, settings, DriveOptions(), torch.device("cpu"))
            )

        t_raw, t_read, t_whole = (best_of(args.repeat, f) for f in (raw, read_and_pair, whole))
        n = args.frames
        size = drive.stat().st_size / 1e6
        print(f"drive: {n} scans + {n} jpeg {config.synth.width}x{config.synth.height}, {size:.1f} MB; "
              f"chain {', '.join(s.name for s in config.stages)} at {config.precompute.input_height}x"
              f"{config.precompute.input_width}, width {config.model.width_multiplier}, 1 torch thread")
        print(f"  (a) mcap raw iteration          {n / t_raw:8.1f} frames/s  {t_raw * 1e3 / n:7.2f} ms/frame")
        print(f"  (b) read + pair + decode        {n / t_read:8.1f} frames/s  {t_read * 1e3 / n:7.2f} ms/frame")
        print(f"  (c) whole calibrate_drive       {n / t_whole:8.1f} frames/s  {t_whole * 1e3 / n:7.2f} ms/frame")
        breakdown = reports[-1]["runtime_s"]
        print(f"      of which read {breakdown['read']:.2f} s, estimate {breakdown['estimate']:.2f} s, "
              f"score {breakdown['score']:.2f} s, total {breakdown['total']:.2f} s")
        print(f"  ratios: (b)/(a) = {t_read / t_raw:.2f}   (c)/(b) = {t_whole / t_read:.2f}")


if __name__ == "__main__":
    main()
