"""Benchmark: ``calibpipe import kitti-raw`` frames per second beside a plain read of the same files, and its memory
at 20 against 100 frames.

Builds a KITTI raw layout of N frames from the 10 real ones in ``realdata/udacity_sfnd`` (linked over and over,
tests/data/importers/kitti_layout.py; HDL-64E scans of ~113k points, 1242x375 PNGs of ~0.68 MB), then, in one run:

(a) plain read: each frame's ``np.fromfile`` of the .bin and the PNG file's bytes, the floor any import pays;
(b) the import (``write_drive`` of a ``KittiRawSource``, what the command runs): the same reads, CameraInfo, the
    PointCloud2 and CompressedImage messages, zstd chunks, the fsync and the rename.

Memory: each of 20 and 100 frames is imported in a fresh process, which prints its peak RSS during the import less
its RSS before it (``/proc/self/status`` after resetting the peak; ``resource.getrusage`` elsewhere) and the peak of
Python's allocations during a second import (``tracemalloc``, numpy buffers included): flat means the same at both
sizes. Target (issue 28): at least 20 frames/s on 2 cores.

    python tests/benchmarks/bench_import.py [--frames 100] [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))  # the layout builder of the tests

from pipeline.core.progress import set_quiet  # noqa: E402
from pipeline.data.importers.drive_output import write_drive  # noqa: E402
from pipeline.data.importers.kitti import KittiRawSource  # noqa: E402
from tests.data.importers.kitti_layout import UDACITY, raw_drive  # noqa: E402


def realdata() -> Path:
    env = os.environ.get("CALIBPIPE_REALDATA")
    return Path(env) if env else REPO.parent / "shared" / "realdata"


def plain_read(drive: Path) -> float:
    """Seconds to read every frame's scan (``np.fromfile``) and image bytes."""
    started = time.perf_counter()
    for scan in sorted((drive / "velodyne_points" / "data").iterdir()):
        np.fromfile(scan, dtype="<f4")
        (drive / "image_02" / "data" / f"{scan.stem}.png").read_bytes()
    return time.perf_counter() - started


def timed_import(drive: Path, out: Path) -> float:
    started = time.perf_counter()
    write_drive(KittiRawSource(drive), out, force=True)
    return time.perf_counter() - started


def _status_kb(field: str) -> int | None:
    """``VmRSS`` / ``VmHWM`` of this process in kB (Linux), None elsewhere."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def _reset_peak_rss() -> bool:
    """Reset the kernel's RSS high-water mark to the current RSS (Linux 4.0+: ``5 > /proc/self/clear_refs``)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def child(frames: int) -> None:
    """In a fresh process: peak RSS growth of one import of ``frames`` over the RSS before it, then tracemalloc's
    peak of another."""
    set_quiet(True)
    with tempfile.TemporaryDirectory() as tmp:
        drive = raw_drive(realdata(), Path(tmp), frames)
        plain_read(drive)  # page cache warm, modules loaded
        if _reset_peak_rss() and _status_kb("VmRSS") is not None:
            before = _status_kb("VmRSS")
            timed_import(drive, Path(tmp) / "a.mcap")
            after = _status_kb("VmHWM")
        else:  # the process's peak so far: growth shows only beyond it
            before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            timed_import(drive, Path(tmp) / "a.mcap")
            after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        tracemalloc.start()
        timed_import(drive, Path(tmp) / "b.mcap")
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        size = (Path(tmp) / "a.mcap").stat().st_size
    print(json.dumps({"frames": frames, "rss_growth_mb": (after - before) / 1024, "traced_peak_mb": peak / 1e6,
                      "drive_mb": size / 1e6}))


def memory(frames: int) -> dict:
    result = subprocess.run([sys.executable, __file__, "--child", str(frames)], capture_output=True, text=True,
                            check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if not (realdata() / UDACITY).is_dir():
        print(f"bench_import: skipped, the real KITTI frames are not at {realdata() / UDACITY} (CALIBPIPE_REALDATA)")
        return
    if args.child:
        child(args.child)
        return
    set_quiet(True)
    with tempfile.TemporaryDirectory() as tmp:
        drive = raw_drive(realdata(), Path(tmp), args.frames)
        read_s = min(plain_read(drive) for _ in range(args.repeat + 1))
        import_s = min(timed_import(drive, Path(tmp) / "drive.mcap") for _ in range(args.repeat))
        size = (Path(tmp) / "drive.mcap").stat().st_size
    n = args.frames
    print(f"KITTI raw, {n} frames (HDL-64E .bin + 1242x375 PNG), {os.cpu_count()} CPUs, best of {args.repeat}:")
    rows = (("(a) plain read (np.fromfile + PNG bytes)", read_s), ("(b) import to MCAP (zstd)", import_s))
    for label, seconds in rows:
        print(f"  {label:41s} {n / seconds:8.1f} frames/s  ({seconds / n * 1000:6.2f} ms/frame)")
    print(f"  drive: {size / 1e6:.1f} MB, {size / n / 1e6:.2f} MB/frame")
    print(f"  import / plain read: {import_s / read_s:.1f}x the time; target >= 20 frames/s: "
          f"{'met' if n / import_s >= 20 else 'NOT met'}")
    small, large = memory(20), memory(n)
    for row in (small, large):
        print(f"  memory, {row['frames']:4d} frames: peak RSS growth {row['rss_growth_mb']:6.1f} MB, traced peak "
              f"{row['traced_peak_mb']:6.1f} MB (drive {row['drive_mb']:.0f} MB)")


if __name__ == "__main__":
    main()
