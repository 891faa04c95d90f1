"""Benchmark: :class:`pipeline.io.mcap_reader.DriveReader` against mcap's raw message iteration (a script, not a test).

Writes a ROS 2 drive with :class:`pipeline.io.mcap_writer.DriveWriter`: 50 VLP-16-like clouds of 28,800 points
(16 rings x 1800 azimuths, ``VELODYNE_XYZIRT``, point_step 22, about 2 % NaN dropouts; 0.63 MB per cloud) at
10 Hz, and 50 jpeg images of 640x480 on their own topic. Then times, best of ``--repeat`` interleaved passes:

(a) mcap ``SeekingReader.iter_messages`` over the cloud topic: read + decompress chunks only;
(b) ``DriveReader.stamps`` of the cloud topic: (a) plus decoding every message for its header;
(c) ``DriveReader.clouds`` of every index: (a) plus decoding, the float32 xyz copy and the NaN filter;
(d) ``DriveReader.images`` of every index of the image topic (jpeg decoding dominates), for scale.

and prints messages/s and MB/s (MB of the cloud messages' bytes; for (d) of the image messages' bytes) and the time
ratio (c)/(a). The product target is (c)/(a) <= 2: reading a cloud costs at most twice mcap's raw iteration.

    .venv/bin/python tests/benchmarks/bench_drive_reader.py [--compression zstd|lz4|none|all] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import cv2
import numpy as np
from mcap.reader import make_reader

from pipeline.io.mcap_reader import DriveReader
from pipeline.io.mcap_writer import COMPRESSIONS, DriveWriter
from pipeline.io.pointcloud2 import VELODYNE_XYZIRT

N_FRAMES = 50
RINGS, AZIMUTHS = 16, 1800
CLOUD_TOPIC, IMAGE_TOPIC = "/velodyne_points", "/camera/image_raw/compressed"
T0 = 1_717_171_717_000_000_000


def scan(rng: np.random.Generator) -> np.ndarray:
    """A sweep over a flat ground and a ring of walls 8-14 m away, in firing order (all rings per azimuth)."""
    elevation = np.deg2rad(np.linspace(-15.0, 15.0, RINGS))[None, :]
    azimuth = np.deg2rad(np.arange(AZIMUTHS) * 360.0 / AZIMUTHS)[:, None]
    ground = np.where(elevation < 0, 1.8 / np.maximum(np.sin(-elevation), 1e-3), np.inf)
    wall = (11.0 + 3.0 * np.sin(4 * azimuth)) / np.cos(elevation)
    range_m = np.minimum(ground, wall) + rng.normal(0, 0.02, (AZIMUTHS, RINGS))
    points = np.zeros((AZIMUTHS, RINGS), VELODYNE_XYZIRT)
    points["x"] = range_m * np.cos(elevation) * np.cos(azimuth)
    points["y"] = range_m * np.cos(elevation) * np.sin(azimuth)
    points["z"] = range_m * np.sin(elevation)
    points["intensity"] = rng.integers(0, 256, (AZIMUTHS, RINGS))
    points["ring"] = np.arange(RINGS)[None, :]
    points["time"] = (np.arange(AZIMUTHS) / AZIMUTHS * 0.1)[:, None]
    points["x"][rng.random((AZIMUTHS, RINGS)) < 0.02] = np.nan
    return points.reshape(-1)


def image(rng: np.random.Generator, index: int) -> np.ndarray:
    yy, xx = np.mgrid[0:480, 0:640]
    img = np.stack([(xx + 4 * index) % 256, yy * 255 // 480, (xx ^ yy) & 255], axis=-1).astype(np.uint8)
    return cv2.GaussianBlur(img, (5, 5), 0) + rng.integers(0, 8, img.shape, dtype=np.uint8)


def write_drive(path: str, compression: str) -> int:
    rng = np.random.default_rng(0)
    with DriveWriter(path, compression=compression) as writer:
        for i in range(N_FRAMES):
            stamp = T0 + i * 100_000_000
            writer.write_cloud(CLOUD_TOPIC, stamp, stamp + 3_000_000, "velodyne", scan(rng))
            writer.write_compressed_image(IMAGE_TOPIC, stamp + 20_000_000, stamp + 25_000_000, "camera", image(rng, i))
    return os.path.getsize(path)


def time_raw(path: str, topic: str) -> tuple[float, int]:
    """Seconds and message bytes of one mcap iter_messages pass over ``topic``."""
    start = time.perf_counter()
    n_bytes = 0
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=[topic]):
            n_bytes += len(message.data)
    return time.perf_counter() - start, n_bytes


def time_stamps(path: str) -> float:
    start = time.perf_counter()
    with DriveReader(path) as reader:
        assert len(reader.stamps(CLOUD_TOPIC)) == N_FRAMES
    return time.perf_counter() - start


def time_clouds(path: str) -> float:
    start = time.perf_counter()
    with DriveReader(path) as reader:
        n_points = sum(len(cloud.xyz) for cloud in reader.clouds(CLOUD_TOPIC, range(N_FRAMES)))
    assert 0.97 * N_FRAMES * RINGS * AZIMUTHS < n_points < N_FRAMES * RINGS * AZIMUTHS
    return time.perf_counter() - start


def time_images(path: str) -> float:
    start = time.perf_counter()
    with DriveReader(path) as reader:
        assert all(frame is not None for frame in reader.images(IMAGE_TOPIC, range(N_FRAMES)))
    return time.perf_counter() - start


def bench(compression: str, repeat: int, workdir: str) -> None:
    path = os.path.join(workdir, f"drive_{compression}.mcap")
    size = write_drive(path, compression)
    runs: dict[str, list[float]] = {"raw": [], "stamps": [], "clouds": [], "images": []}
    for _ in range(repeat):  # interleaved, so a load spike on a shared box hits every case alike
        raw_s, cloud_bytes = time_raw(path, CLOUD_TOPIC)
        runs["raw"].append(raw_s)
        runs["stamps"].append(time_stamps(path))
        runs["clouds"].append(time_clouds(path))
        runs["images"].append(time_images(path))
    image_bytes = time_raw(path, IMAGE_TOPIC)[1]
    best = {case: min(seconds) for case, seconds in runs.items()}
    print(f"[{compression}] {N_FRAMES} clouds x {RINGS * AZIMUTHS} pts ({cloud_bytes / N_FRAMES / 1e6:.2f} MB each) "
          f"+ {N_FRAMES} jpeg 640x480 ({image_bytes / N_FRAMES / 1e3:.0f} kB each), file {size / 1e6:.1f} MB")
    cases = (
        ("(a) mcap iter_messages, cloud topic", "raw", cloud_bytes),
        ("(b) DriveReader.stamps, cloud topic", "stamps", cloud_bytes),
        ("(c) DriveReader.clouds, every index", "clouds", cloud_bytes),
        ("(d) DriveReader.images, every index", "images", image_bytes),
    )
    for label, case, n_bytes in cases:
        seconds = best[case]
        print(f"  {label:38s} {N_FRAMES / seconds:7.1f} msg/s  {n_bytes / 1e6 / seconds:6.0f} MB/s"
              f"  {1e3 * seconds / N_FRAMES:5.2f} ms/msg")
    print(f"  time ratio (b)/(a) = {best['stamps'] / best['raw']:.2f}   (c)/(a) = {best['clouds'] / best['raw']:.2f}"
          f"   (target (c)/(a) <= 2)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compression", default="zstd", choices=[*COMPRESSIONS, "all"])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_drive_reader_") as workdir:
        for compression in COMPRESSIONS if args.compression == "all" else [args.compression]:
            bench(compression, args.repeat, workdir)


if __name__ == "__main__":
    main()
