"""Benchmark of :mod:`pipeline.core.depth`: sparse z-buffered depth images at 1920x1200 (a script, not a test).

Cloud: the real RELLIS-3D Ouster OS1-64 scan ``utils/example/000104.bin`` (131,072 points, no-return zeros included)
in the camera frame, ``T_cam_os1 = inv(transforms.yaml)``; a synthetic random cloud of the same size if the file is
absent. Camera: RELLIS-3D ``K`` and plumb_bob ``D``, 1920x1200. Each case is timed in blocks of consecutive runs
(after a pause and a warm-up), the blocks of all cases alternating over several passes; median (and best) over all
runs. Blocks, not one-run interleaving: torch's OpenMP threads and OpenBLAS's threads (numpy's ``@``) spin-wait after
each call, and on a 2-core machine interleaving single runs makes them fight ((a)'s median got several times
slower).

(a) ``depth_image`` (torch CPU, float32): distortion + fold-back guard + nearest-wins z-buffer;
(b) the straightforward baseline: ``cv2.projectPoints`` (float64) on the points in front + the same guard +
    ``np.minimum.at`` into an ``inf`` image, then ``inf -> 0``;
(c) LCCNet-style: pinhole only (no distortion), ``depth[v, u] = z / 80`` by NumPy fancy indexing, no z-buffer
    (last point wins), float32;
(d) ``depth_images`` on a batch of 16 clouds (the scan under 16 different small perturbations, as in training):
    one flat scatter, with one shared camera and with 16 distinct cameras; and a Python loop of 16 ``depth_image``
    calls, for comparison.

Targets: (b)/(a) >= 5 and (a)/(c) <= 1.5.

    .venv/bin/python tests/benchmarks/bench_depth.py [--runs 20] [--passes 3] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from pipeline.core.camera import PinholeCamera
from pipeline.core.depth import CameraTensor, depth_image, depth_images
from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform, transform_points
from pipeline.io.rellis_files import (
    RELLIS_CAMERA_INFO,
    RELLIS_DISTORTION,
    RELLIS_IMAGE_SIZE,
    read_bin,
    read_transforms_yaml,
)

EXAMPLE = Path(__file__).resolve().parents[2].parent / "shared" / "realdata" / "rellis3d" / "utils" / "example"
N_POINTS = 131_072
BATCH = 16
MAX_DEPTH = 80.0


def load_cloud() -> tuple[np.ndarray, str]:
    """(N, 3) float32 camera-frame points and a description of where they came from."""
    scan, tf = EXAMPLE / "000104.bin", EXAMPLE / "transforms.yaml"
    if scan.is_file() and tf.is_file():
        T_cam_os1 = invert_transform(read_transforms_yaml(tf))
        xyz = read_bin(scan)[:, :3]
        return transform_points(T_cam_os1, xyz).astype(np.float32), f"RELLIS-3D {scan.name} (Ouster OS1-64)"
    rng = np.random.default_rng(0)  # synthetic: a sphere shell of ranges 2..100 m around the camera
    d = rng.normal(size=(N_POINTS, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return (d * rng.uniform(2.0, 100.0, (N_POINTS, 1))).astype(np.float32), "synthetic random cloud"


def baseline_cv2(cam: PinholeCamera, pc: np.ndarray) -> np.ndarray:
    """(b) cv2.projectPoints + fold-back guard + np.minimum.at z-buffer (float64), same conventions as (a)."""
    p = pc[pc[:, 2] > 0].astype(np.float64)
    uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), cam.K, cam.D)
    uv = uv.reshape(-1, 2)
    x = p[:, 0] / p[:, 2]
    y = p[:, 1] / p[:, 2]
    col = np.floor(uv[:, 0] + 0.5)
    row = np.floor(uv[:, 1] + 0.5)
    ok = (x * x + y * y < cam.max_r2) & (col >= 0) & (col < cam.width) & (row >= 0) & (row < cam.height)
    depth = np.full((cam.height, cam.width), np.inf)
    np.minimum.at(depth, (row[ok].astype(np.intp), col[ok].astype(np.intp)), p[ok, 2] / MAX_DEPTH)
    depth[np.isinf(depth)] = 0.0
    return depth


def lccnet_style(K: np.ndarray, width: int, height: int, pc: np.ndarray) -> np.ndarray:
    """(c) LCCNet's lidar_project_depth: pinhole, floor, no z-buffer (fancy assignment, last point wins)."""
    uvz = pc @ K.T
    z = uvz[:, 2]
    u = uvz[:, 0] / (z + 1e-10)
    v = uvz[:, 1] / (z + 1e-10)
    m = (u > 0) & (u < width) & (v > 0) & (v < height) & (z > 0)
    depth = np.zeros((height, width), np.float32)
    depth[v[m].astype(np.uint32), u[m].astype(np.uint32)] = z[m] / MAX_DEPTH
    return depth


def perturbed_batch(pc: np.ndarray, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    clouds = []
    for _ in range(BATCH):
        H = make_transform(euler_xyz_to_matrix(*rng.uniform(-0.05, 0.05, 3)), rng.uniform(-0.2, 0.2, 3))
        clouds.append(transform_points(H, pc).astype(np.float32))
    points = torch.from_numpy(np.concatenate(clouds))
    batch_index = torch.arange(BATCH).repeat_interleave(pc.shape[0])
    return points, batch_index


def time_blocks(cases: dict, runs: int, passes: int) -> dict[str, np.ndarray]:
    """Seconds per call of each case: ``passes`` x (pause, 2 warm-up calls, ``runs`` timed calls) per case."""
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(passes):
        for k, f in cases.items():
            time.sleep(0.3)  # let the other library's worker threads stop spinning
            f()
            f()
            for _ in range(runs):
                t0 = time.perf_counter()
                f()
                times[k].append(time.perf_counter() - t0)
    return {k: np.asarray(v) for k, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=20, help="timed calls per block (batch cases: a quarter)")
    parser.add_argument("--passes", type=int, default=3, help="blocks per case")
    parser.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1), help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)

    pc, source = load_cloud()
    width, height = RELLIS_IMAGE_SIZE
    cam = PinholeCamera.from_intrinsics(*RELLIS_CAMERA_INFO, RELLIS_DISTORTION, width, height)
    cam_t = CameraTensor.from_camera(cam)
    points = torch.from_numpy(pc)
    K32 = cam.K.astype(np.float32)
    print(f"cloud: {source}, {pc.shape[0]} points, {int((pc[:, 2] > 0).sum())} in front; image {width}x{height}")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; numpy {np.__version__}; "
          f"cv2 {cv2.__version__}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")

    # sanity: (a) and (b) draw the same image (float32 vs float64 arithmetic)
    a = depth_image(points, cam_t).numpy()
    b = baseline_cv2(cam, pc)
    lit_a, lit_b = a > 0, b > 0
    print(f"lit pixels: (a) {int(lit_a.sum())}, (b) {int(lit_b.sum())}, differing {int((lit_a != lit_b).sum())}; "
          f"max |a-b| on common pixels {np.abs(a - b)[lit_a & lit_b].max():.2e}; "
          f"(c) lit {int((lccnet_style(K32, width, height, pc) > 0).sum())}")

    cases = {
        "a": lambda: depth_image(points, cam_t),
        "b": lambda: baseline_cv2(cam, pc),
        "c": lambda: lccnet_style(K32, width, height, pc),
    }
    times = time_blocks(cases, args.runs, args.passes)
    med = {k: 1e3 * float(np.median(v)) for k, v in times.items()}
    best = {k: 1e3 * float(np.min(v)) for k, v in times.items()}
    names = {
        "a": "depth_image (torch CPU, distortion, z-buffer)",
        "b": "cv2.projectPoints + np.minimum.at",
        "c": "LCCNet-style numpy (pinhole, no z-buffer)",
    }
    for k in cases:
        print(f"({k}) {names[k]:<48s} {med[k]:8.2f} ms/frame (best {best[k]:.2f})")
    print(f"(b)/(a) = {med['b'] / med['a']:.1f}x  (best {best['b'] / best['a']:.1f}x; target >= 5)")
    print(f"(a)/(c) = {med['a'] / med['c']:.2f}x (best {best['a'] / best['c']:.2f}x; target <= 1.5)")
    print(f"load average after the single-frame cases: {os.getloadavg()[0]:.2f}")

    # (d) batch of 16
    rng = np.random.default_rng(1)
    bpoints, bindex = perturbed_batch(pc, rng)
    cams_same = CameraTensor.from_cameras([cam] * BATCH)
    cams_diff = CameraTensor.from_cameras(
        [PinholeCamera.from_intrinsics(cam.fx * (1 + 0.001 * i), cam.fy, cam.cx + i, cam.cy, cam.D, width, height)
         for i in range(BATCH)]
    )
    starts = np.arange(BATCH) * pc.shape[0]
    chunks = [bpoints[s : s + pc.shape[0]] for s in starts]
    batch_cases = {
        "flat, one camera": lambda: depth_images(bpoints, bindex, cams_same),
        "flat, 16 cameras": lambda: depth_images(bpoints, bindex, cams_diff),
        "loop of depth_image": lambda: torch.stack([depth_image(c, cam_t) for c in chunks])[:, None],
    }
    assert torch.equal(batch_cases["flat, one camera"](), batch_cases["loop of depth_image"]())
    btimes = time_blocks(batch_cases, max(3, args.runs // 4), args.passes)
    for k, v in btimes.items():
        print(f"(d) depth_images B={BATCH}, {k:<22s} {1e3 * np.median(v) / BATCH:8.2f} ms/frame "
              f"({1e3 * np.median(v):.1f} ms/batch, best {1e3 * np.min(v):.1f})")


if __name__ == "__main__":
    main()
