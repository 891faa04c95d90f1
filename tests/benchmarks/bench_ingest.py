"""Benchmark: ingest frames per second against decoding the same images alone.

Builds a RELLIS-3D tree of N frames from the real example (1920x1200 JPEG, Velodyne and Ouster scans, linked N times
with increasing timestamps; a small synthetic world where the real data is absent), then times
(a) decoding every image with OpenCV, one process, and (b) ``write_store`` (index, decode, RGB, zstd chunk writes,
points) with 1 and 2 joblib workers. Target: ingest within 1.5x of decode alone.

    python tests/benchmarks/bench_ingest.py [--frames 24]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pipeline import rellis_files as rf
from pipeline.datasets.rellis3d import index_rellis3d
from pipeline.ingest import write_store

EXAMPLE = Path(__file__).resolve().parents[2].parent / "shared" / "realdata" / "rellis3d" / "utils" / "example"


def real_tree(root: Path, frames: int) -> Path:
    seq = root / "Rellis-3D" / "00000"
    for folder in ("pylon_camera_node", "os1_cloud_node_kitti_bin", "os1_cloud_node_color_ply", "vel_cloud_node_kitti_bin"):
        (seq / folder).mkdir(parents=True)
    t0 = 1581624663_149_000_000
    for i in range(frames):
        stamp = t0 + i * 100_000_000
        (seq / "pylon_camera_node" / rf.image_file_name(i, stamp)).symlink_to(EXAMPLE / "frame000104-1581624663_149.jpg")
        (seq / "os1_cloud_node_color_ply" / rf.ply_file_name(i, stamp + 21_000_000)).symlink_to(EXAMPLE / "frame000104-1581624663_170.ply")
        (seq / "os1_cloud_node_kitti_bin" / rf.scan_file_name(i)).symlink_to(EXAMPLE / "000104.bin")
        (seq / "vel_cloud_node_kitti_bin" / rf.scan_file_name(i)).symlink_to(EXAMPLE / "vel000104.bin")
    for name in ("camera_info.txt", "transforms.yaml", "vel2os1.yaml"):
        (seq / name).symlink_to(EXAMPLE / name)
    return root


def synthetic_tree(root: Path, frames: int) -> Path:
    from pipeline.config import SynthConfig
    from pipeline.synth.dataset import write_world

    write_world(root, SynthConfig(sequences=1, frames=frames, drives=0, lidar="both", width=960, height=600), jobs=2)
    return root


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=24)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-ingest-"))
    try:
        source = "real RELLIS-3D example" if EXAMPLE.is_dir() else "synthetic 960x600"
        tree = real_tree(work / "tree", args.frames) if EXAMPLE.is_dir() else synthetic_tree(work / "tree", args.frames)
        index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
        paths = [f.image_path for f in index.frames]
        cv2.imdecode(np.fromfile(paths[0], np.uint8), cv2.IMREAD_COLOR)  # warm up
        t = time.perf_counter()
        for p in paths:
            cv2.imdecode(np.fromfile(p, np.uint8), cv2.IMREAD_COLOR)
        decode = (time.perf_counter() - t) / len(paths)
        print(f"source: {source}, {len(paths)} frames, image {cv2.imread(str(paths[0])).shape[1::-1]}")
        print(f"decode only (1 process):   {1 / decode:7.1f} frames/s  ({decode * 1e3:.1f} ms/frame)")
        for jobs in (1, 2):
            out = work / f"store-{jobs}.zarr"
            t = time.perf_counter()
            write_store(out, index, jobs=jobs, compression_level=3, skip_errors=False)
            per_frame = (time.perf_counter() - t) / len(paths)
            print(f"ingest, {jobs} worker(s):      {1 / per_frame:7.1f} frames/s  ({per_frame * 1e3:.1f} ms/frame)  "
                  f"ratio to decode: {per_frame / decode:.2f}x  (target <= 1.5x)")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
