"""Benchmark: ingest time per frame against only decoding the same source files.

Builds a RELLIS-3D tree of N frames from the real example (1920x1200 JPEG, Velodyne and Ouster scans, linked N times
with increasing timestamps; a small synthetic world where the real data is absent), then times, in one run:

(a) decode only, one process: each frame's image (``read_image``: read the file, ``cv2.imdecode``) and its scan
    (``read_scan``: read the .bin, drop no-returns, rings), which is the floor any ingest has to pay;
(b) ``write_store`` in-process (``jobs=1``) and with 2 joblib workers: read and check-decode each image, read the
    scan, append the image file's bytes and the points to the store (schema 2);
(c) for comparison, what schema 1 added on top: writing each decoded RGB frame as a zstd level-1 chunk (the old
    default zstd level 1), and the size that took.

Target: ingest within 1.5x of decode alone. Prints ms/frame, the ratios and the store sizes.

    python tests/benchmarks/bench_ingest.py [--frames 48] [--repeat 2]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import zarr
from zarr.codecs import ZstdCodec

from pipeline.data.frames import read_image, read_scan
from pipeline.data.ingest import write_store
from pipeline.data.rellis3d import index_rellis3d
from pipeline.io import rellis_files as rf

EXAMPLE = Path(__file__).resolve().parents[2].parent / "shared" / "realdata" / "rellis3d" / "utils" / "example"


def real_tree(root: Path, frames: int) -> Path:
    seq = root / "Rellis-3D" / "00000"
    for folder in (
        "pylon_camera_node",
        "os1_cloud_node_kitti_bin",
        "os1_cloud_node_color_ply",
        "vel_cloud_node_kitti_bin",
    ):
        (seq / folder).mkdir(parents=True)
    t0 = 1581624663_149_000_000
    for i in range(frames):
        stamp = t0 + i * 100_000_000
        (seq / "pylon_camera_node" / rf.image_file_name(i, stamp)).symlink_to(
            EXAMPLE / "frame000104-1581624663_149.jpg"
        )
        (seq / "os1_cloud_node_color_ply" / rf.ply_file_name(i, stamp + 21_000_000)).symlink_to(
            EXAMPLE / "frame000104-1581624663_170.ply"
        )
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


def folder_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def time_decode(index) -> float:
    """Seconds per frame to read and decode each frame's image and scan, one process."""
    read_image(index.frames[0].image_path)  # warm up (and the page cache)
    t = time.perf_counter()
    for frame in index.frames:
        read_image(frame.image_path)
        read_scan(frame)
    return (time.perf_counter() - t) / len(index.frames)


def time_decode_images(index) -> float:
    """Seconds per frame to read and decode each frame's image alone."""
    t = time.perf_counter()
    for frame in index.frames:
        read_image(frame.image_path)
    return (time.perf_counter() - t) / len(index.frames)


def time_schema1_images(index, work: Path) -> tuple[float, int]:
    """Seconds per frame and bytes for schema 1's image part alone: decoded RGB as zstd level-1 chunks."""
    width, height = index.sequences[0].image_size
    array = zarr.open_group(str(work / "schema1.zarr"), mode="w").create_array(
        "images", shape=(len(index.frames), height, width, 3), chunks=(1, height, width, 3), dtype="uint8",
        compressors=ZstdCodec(level=1), fill_value=0)
    rgb = [cv2.cvtColor(read_image(f.image_path), cv2.COLOR_BGR2RGB) for f in index.frames]
    t = time.perf_counter()
    for i, image in enumerate(rgb):
        array[i] = image
    per_frame = (time.perf_counter() - t) / len(index.frames)
    size = folder_bytes(work / "schema1.zarr")
    shutil.rmtree(work / "schema1.zarr")
    return per_frame, size


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--repeat", type=int, default=2,
                        help="time each this many times, report the best (the first run with workers starts them)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-ingest-"))
    try:
        source = "real RELLIS-3D example" if EXAMPLE.is_dir() else "synthetic 960x600"
        tree = real_tree(work / "tree", args.frames) if EXAMPLE.is_dir() else synthetic_tree(work / "tree", args.frames)
        index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
        n = len(index.frames)
        decode = min(time_decode(index) for _ in range(args.repeat))
        image_only = time_decode_images(index)
        width, height = index.sequences[0].image_size
        source_bytes = sum(f.image_path.stat().st_size for f in index.frames)
        print(f"source: {source}, {n} frames, image {width}x{height}, {source_bytes / n / 1e6:.2f} MB per image file")
        print(f"decode only (image + scan, 1 process): {decode * 1e3:6.1f} ms/frame  ({1 / decode:5.1f} frames/s; "
              f"image alone {image_only * 1e3:.1f} ms)")
        store_size = 0
        for jobs in (1, 2):
            out = work / f"store-{jobs}.zarr"
            times = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                write_store(out, index, jobs=jobs, skip_errors=False)
                times.append((time.perf_counter() - t) / n)
                store_size = folder_bytes(out)
                shutil.rmtree(out)
            per_frame = min(times)
            label = "in-process (jobs=1)" if jobs == 1 else "2 joblib workers   "
            verdict = "meets" if per_frame <= 1.5 * decode else "MISSES"
            print(f"ingest, {label}:   {per_frame * 1e3:6.1f} ms/frame  ({1 / per_frame:5.1f} frames/s)  "
                  f"ratio to decode {per_frame / decode:.2f}x  ({verdict} the 1.5x target)  "
                  f"[runs: {', '.join(f'{x * 1e3:.1f}' for x in times)} ms/frame]")
        old_write, old_images = time_schema1_images(index, work)
        print(f"store (schema 2): {store_size / 1e6:.1f} MB for {n} frames ({store_size / n / 1e6:.2f} MB/frame), "
              f"of which image bytes {source_bytes / 1e6:.1f} MB")
        print(f"schema 1's image chunks for comparison: {old_images / 1e6:.1f} MB "
              f"({old_images / n / 1e6:.2f} MB/frame), {old_write * 1e3:.1f} ms/frame to write on top of the decode")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
