"""Benchmark: reading Velodyne-layout PointCloud2 clouds from a drive MCAP (a script, not a test).

Writes 50 clouds of 57,600 points (32 rings x 1800 azimuths, ``VELODYNE_XYZIRT``, 22 B/point, 1.27 MB per
cloud) of a synthetic street-like scene to a temporary MCAP, then times, best of ``--repeat`` interleaved
passes:

(a) ``iter_messages``: read + decompress chunks only;
(b) ``iter_decoded_messages`` + ``cloud_to_array`` + ``xyz_float32``: what a consumer of xyz pays.

and prints clouds/s and MB/s for each and the time ratio (b)/(a).

    python tests/benchmarks/bench_pointcloud2.py [--compression zstd|lz4|none|all] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.io.mcap_writer import COMPRESSIONS, DriveWriter
from pipeline.io.pointcloud2 import VELODYNE_XYZIRT, cloud_to_array, xyz_float32

N_CLOUDS = 50
RINGS, AZIMUTHS = 32, 1800
TOPIC = "/velodyne_points"
T0 = 1_717_171_717_000_000_000


def synthetic_scan(rng: np.random.Generator, index: int) -> np.ndarray:
    """One sweep of a ground plane and walls, with range noise and a few dropouts (NaN), in ring order."""
    elevation = np.deg2rad(np.linspace(-25.0, 15.0, RINGS))[:, None]
    azimuth = np.deg2rad(np.arange(AZIMUTHS) * (360.0 / AZIMUTHS))[None, :]
    height = 1.8
    ground = np.where(elevation < 0, height / np.maximum(np.sin(-elevation), 1e-3), np.inf)
    wall = 12.0 + 3.0 * np.sin(3 * azimuth + 0.05 * index)
    rng_m = np.minimum(ground, wall / np.maximum(np.cos(elevation), 1e-3))
    rng_m = np.minimum(rng_m + rng.normal(0, 0.02, (RINGS, AZIMUTHS)), 120.0)
    pts = np.zeros((RINGS, AZIMUTHS), VELODYNE_XYZIRT)
    pts["x"] = rng_m * np.cos(elevation) * np.cos(azimuth)
    pts["y"] = rng_m * np.cos(elevation) * np.sin(azimuth)
    pts["z"] = rng_m * np.sin(elevation)
    pts["intensity"] = rng.integers(0, 256, (RINGS, AZIMUTHS))
    pts["ring"] = np.arange(RINGS)[:, None]
    pts["time"] = (np.arange(AZIMUTHS) / AZIMUTHS * 0.1)[None, :]
    dropouts = rng.random((RINGS, AZIMUTHS)) < 0.02
    for axis in "xyz":
        pts[axis][dropouts] = np.nan
    return pts.T.reshape(-1)  # firing order: all rings per azimuth, as the driver emits them


def write_drive(path: str, compression: str) -> int:
    rng = np.random.default_rng(0)
    with DriveWriter(path, compression=compression) as writer:
        for i in range(N_CLOUDS):
            stamp = T0 + i * 100_000_000
            writer.write_cloud(TOPIC, stamp, stamp + 3_000_000, "velodyne", synthetic_scan(rng, i))
    return os.path.getsize(path)


def time_raw(path: str) -> tuple[float, int]:
    start = time.perf_counter()
    n_bytes = 0
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=[TOPIC]):
            n_bytes += len(message.data)
    return time.perf_counter() - start, n_bytes


def time_decoded_xyz(path: str) -> tuple[float, int]:
    start = time.perf_counter()
    n_points = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, cloud in reader.iter_decoded_messages(topics=[TOPIC]):
            xyz = xyz_float32(cloud_to_array(cloud))
            n_points += len(xyz)
    return time.perf_counter() - start, n_points


def bench(compression: str, repeat: int, workdir: str) -> None:
    path = os.path.join(workdir, f"velodyne_{compression}.mcap")
    size = write_drive(path, compression)
    raw_runs, xyz_runs = [], []
    for _ in range(repeat):  # interleaved, so a load spike on a shared box hits both alike
        raw_runs.append(time_raw(path))
        xyz_runs.append(time_decoded_xyz(path))
    (raw_s, raw_bytes), (xyz_s, n_points) = min(raw_runs), min(xyz_runs)
    assert n_points == N_CLOUDS * RINGS * AZIMUTHS
    mb = raw_bytes / 1e6
    print(f"[{compression}] {N_CLOUDS} clouds x {RINGS * AZIMUTHS} pts, {mb / N_CLOUDS:.2f} MB/cloud raw, "
          f"file {size / 1e6:.1f} MB (ratio {raw_bytes / size:.2f})")
    timings = (("(a) iter_messages", raw_s), ("(b) decoded + cloud_to_array + xyz_float32", xyz_s))
    for label, seconds in timings:
        print(f"  {label:44s} {N_CLOUDS / seconds:7.1f} clouds/s  {mb / seconds:6.0f} MB/s"
              f"  {1e3 * seconds / N_CLOUDS:5.2f} ms/cloud")
    print(f"  time ratio (b)/(a) = {xyz_s / raw_s:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compression", default="zstd", choices=[*COMPRESSIONS, "all"])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_pointcloud2_") as workdir:
        for compression in COMPRESSIONS if args.compression == "all" else [args.compression]:
            bench(compression, args.repeat, workdir)


if __name__ == "__main__":
    main()
