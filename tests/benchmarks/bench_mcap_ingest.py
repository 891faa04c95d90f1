"""Benchmark: reading a logged drive's frames for ingest (``dataset.kind: mcap``), against reading each from the start.

Records one synthetic ROS 2 drive of N frames per size (Velodyne PointCloud2 + JPEG CompressedImage, 192x120), indexes
it as ingest does, then times, in one run and one process:

(a) ``read_mcap_frame`` over every frame in drive order, as an ingest worker does: the topics' log times read once
    per drive, then each scan and image read from the chunks that hold it;
(b) the same frames from a reader that knows no log times, so every read walks its topic from the first message
    (what ingest did before 2026-12-18): the cost grows with N squared.

Target: (a) grows linearly with N (its ms/frame stays flat) and is faster than (b) from a few dozen frames on. Prints
ms/frame per size and the ratio (b) / (a).

    python tests/benchmarks/bench_mcap_ingest.py [--frames 24 96] [--repeat 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import yaml

from pipeline.config import DatasetConfig, FleetConfig, SynthConfig
from pipeline.data import mcap_frames
from pipeline.data.mcap_dataset import index_mcap_drives
from pipeline.io.mcap_reader import DriveReader
from pipeline.synth.drive import write_drive

SYNTH = SynthConfig(seed=3, width=192, height=120, drive_lidar_layout="velodyne", drive_image="jpeg")


def _drive(root: Path, frames: int) -> list:
    truth = write_drive(root / "drives" / "car", 0, replace(SYNTH, drive_frames=frames), jobs=2)
    (root / "car.yaml").write_text(yaml.safe_dump({"T_cam_lidar": truth["T_cam_lidar"]["matrix"]}))
    index = index_mcap_drives(root / "drives", DatasetConfig(kind="mcap", trusted=str(root / "car.yaml")),
                              FleetConfig(), 0)
    return index.frames


def _time(frames: list, forget_log_times: bool, repeat: int) -> float:
    """Best ms per frame of reading ``frames`` in order; ``forget_log_times``: as a reader without them (b)."""
    kept = DriveReader.log_times
    if forget_log_times:
        DriveReader.log_times = lambda self, topic: []  # nothing kept: every read walks its topic from the start
    try:
        best = float("inf")
        for _ in range(repeat):
            mcap_frames._open_drives.clear()
            started = time.perf_counter()
            for frame in frames:
                mcap_frames.read_mcap_frame(frame)
            best = min(best, time.perf_counter() - started)
            for reader in mcap_frames._open_drives.values():
                reader.close()
    finally:
        DriveReader.log_times = kept
    return best * 1000 / len(frames)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[24, 96])
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    print(f"{'frames':>7} {'(a) ms/frame':>13} {'(b) ms/frame':>13} {'(b)/(a)':>8}")
    for n in args.frames:
        with tempfile.TemporaryDirectory() as folder:
            frames = _drive(Path(folder), n)
            local = _time(frames, False, args.repeat)
            from_start = _time(frames, True, args.repeat)
        print(f"{len(frames):>7} {local:>13.2f} {from_start:>13.2f} {from_start / local:>8.2f}")


if __name__ == "__main__":
    main()
