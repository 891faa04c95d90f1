"""Benchmark: reading the 20 CLAIM KITTI clouds (PCD ``DATA binary_compressed``, ~124k points, 1.6-1.8 MB each) with
:func:`pipeline.io.pcd.read_pcd` (a script, not a test).

Times, best of ``--repeat`` interleaved passes over the 20 files (so a load spike on a shared box hits each alike):

(a) ``np.fromfile`` of the file's bytes: the cost of reading them, the floor;
(b) ``lzf.decompress`` of the LZF payload alone (the bytes already in memory): the decompressor's share;
(c) ``read_pcd``: read, parse the header, decompress, split the columns, drop non-finite rows.

and prints ms per cloud for each and the ratio (c)/(a). Skips (exit 0) when the real data are absent.

    python tests/benchmarks/bench_pcd.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import struct
import sys
import time
from pathlib import Path

import lzf
import numpy as np

from pipeline.io.pcd import read_pcd, read_pcd_header

REPO = Path(__file__).resolve().parents[2]
CLOUDS = Path("claim/example_dataset/KITTI/pcd")


def realdata() -> Path:
    env = os.environ.get("CALIBPIPE_REALDATA")
    return Path(env) if env else REPO.parent / "shared" / "realdata"


def payload(path: Path) -> tuple[bytes, int]:
    header = read_pcd_header(path)
    raw = path.read_bytes()
    compressed, uncompressed = struct.unpack_from("<II", raw, header.data_offset)
    return raw[header.data_offset + 8:header.data_offset + 8 + compressed], uncompressed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    folder = realdata() / CLOUDS
    paths = sorted(folder.glob("*.pcd"))
    if not paths:
        print(f"skipped: no clouds in {folder} (set CALIBPIPE_REALDATA)")
        return
    payloads = [payload(p) for p in paths]
    megabytes = sum(p.stat().st_size for p in paths) / 1e6
    points = sum(len(read_pcd(p).points) for p in paths)
    best = {"fromfile": np.inf, "lzf": np.inf, "read_pcd": np.inf}
    for _ in range(args.repeat):
        start = time.perf_counter()
        for p in paths:
            np.fromfile(p, dtype=np.uint8)
        best["fromfile"] = min(best["fromfile"], time.perf_counter() - start)
        start = time.perf_counter()
        for data, size in payloads:
            lzf.decompress(data, size)
        best["lzf"] = min(best["lzf"], time.perf_counter() - start)
        start = time.perf_counter()
        for p in paths:
            read_pcd(p)
        best["read_pcd"] = min(best["read_pcd"], time.perf_counter() - start)
    n = len(paths)
    print(f"{n} clouds, {points / n:,.0f} points and {megabytes / n:.2f} MB each; best of {args.repeat} passes; "
          f"numpy {np.__version__}, Python {sys.version.split()[0]}")
    labels = {"fromfile": "(a) np.fromfile of the bytes", "lzf": "(b) lzf.decompress of the payload",
              "read_pcd": "(c) read_pcd"}
    for key, label in labels.items():
        seconds = best[key]
        print(f"  {label:36s} {seconds / n * 1e3:7.2f} ms/cloud  {megabytes / seconds:8.0f} MB/s")
    print(f"  read_pcd / np.fromfile: {best['read_pcd'] / best['fromfile']:.1f}x")


if __name__ == "__main__":
    main()
