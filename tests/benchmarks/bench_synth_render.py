"""Benchmark of the synthetic renderer: frames/s for a camera image + a LiDAR scan, and the camera/LiDAR split.

Cases:
  (a) full:  1920x1200 RELLIS-3D camera (plumb_bob rays) + Ouster OS1-64 scan (131,072 beams)
  (b) small: 384x240 camera (the same lens, scaled) + Velodyne VLP-32C scan (57,600 beams)

Run:  .venv/bin/python tests/benchmarks/bench_synth_render.py [--frames N] [--preview /tmp/synth_preview.png]
                                                              [--processes 2]

Times are wall clock per frame in one process (plus its CPU time, the better measure when other jobs share the
machine), median over ``--frames`` vehicle poses in one generated scene. ``--processes N`` also renders the small
case in N worker processes at once, as the dataset writer does (joblib), and prints the aggregate frames/s.
``--preview`` writes the small case's image side by side with a depth-coloured LiDAR overlay (own pinhole +
plumb_bob projection), the rendered depth and the object-id boundaries.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import invert_transform, make_transform
from pipeline.synth.scene import generate_scene
from pipeline.synth.sensors import OS1_64, VLP32_ULTRA_PUCK, LidarModel, render_camera, scan_lidar

RELLIS_K = (2813.643275, 2808.326079, 969.285772, 624.049972)  # camera_info.txt of the real example
RELLIS_D = (-0.134313, -0.025905, 0.002181, 0.00084, 0.0)  # utils/lidar2img.ipynb
R_BASE_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical frame on an x-forward base
T_BASE_CAM = make_transform(R_BASE_CAM, [0.3, 0.0, 1.75])
T_BASE_LIDAR = make_transform(np.eye(3), [0.0, 0.0, 1.95])


def _project(K: np.ndarray, D: np.ndarray, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Own quick pinhole + plumb_bob projection (the preview's overlay does not use pipeline.core.camera)."""
    z = p_cam[:, 2]
    x = p_cam[:, 0] / z
    y = p_cam[:, 1] / z
    k1, k2, p1, p2, k3 = D
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1), z


def _run_case(scene, camera: PinholeCamera, model: LidarModel, poses: list[np.ndarray]) -> dict:
    rays = camera.pixel_grid_rays()
    wall_cam, wall_lidar, cpu_cam, cpu_lidar = [], [], [], []
    out = None
    for i, T_world_base in enumerate(poses):
        T_wc = T_world_base @ T_BASE_CAM
        T_wl = T_world_base @ T_BASE_LIDAR
        c0, t0 = time.process_time(), time.perf_counter()
        render = render_camera(scene, rays, T_wc, np.random.default_rng(i))
        c1, t1 = time.process_time(), time.perf_counter()
        scan = scan_lidar(scene, model, T_wl, np.random.default_rng(i))
        c2, t2 = time.process_time(), time.perf_counter()
        wall_cam.append(t1 - t0)
        wall_lidar.append(t2 - t1)
        cpu_cam.append(c1 - c0)
        cpu_lidar.append(c2 - c1)
        if out is None:
            out = (render, scan, T_wc, T_wl)
    return {
        "wall_cam": np.median(wall_cam), "wall_lidar": np.median(wall_lidar),
        "cpu_cam": np.median(cpu_cam), "cpu_lidar": np.median(cpu_lidar), "first": out,
    }


def _write_preview(path: str, camera: PinholeCamera, result: dict, scale: int) -> None:
    render, scan, T_wc, T_wl = result["first"]
    img = render.image_bgr
    T_cam_lidar = invert_transform(T_wc) @ T_wl
    pts = scan.points[scan.valid, :3].astype(np.float64)
    p_cam = pts @ T_cam_lidar[:3, :3].T + T_cam_lidar[:3, 3]
    # within ~30 deg of the axis only: plumb_bob folds wide-angle points back into the image
    front = (p_cam[:, 2] > 0.5) & (np.hypot(p_cam[:, 0], p_cam[:, 1]) < 0.6 * p_cam[:, 2])
    uv, z = _project(camera.K, camera.D, p_cam[front])
    H, W = img.shape[:2]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    uv, z = uv[inside], z[inside]
    big = cv2.resize(img, (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
    overlay = (big * 0.55).astype(np.uint8)
    colours = cv2.applyColorMap(np.clip(255 * (1 - z / 40.0), 0, 255).astype(np.uint8)[:, None], cv2.COLORMAP_JET)
    for (u, v), c in zip(uv[np.argsort(-z)], colours[np.argsort(-z), 0]):
        cv2.circle(overlay, (int(u * scale + scale / 2), int(v * scale + scale / 2)), max(1, scale // 2),
                   tuple(int(k) for k in c), -1)
    ids = render.object_id
    edges = np.zeros_like(ids, dtype=bool)
    edges[:, 1:] |= ids[:, 1:] != ids[:, :-1]
    edges[1:, :] |= ids[1:, :] != ids[:-1, :]
    id_img = cv2.resize((edges * 255).astype(np.uint8), (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
    depth = render.depth.copy()
    depth[~np.isfinite(depth)] = 0
    depth_img = cv2.applyColorMap(np.clip(255 * (1 - depth / 40.0), 0, 255).astype(np.uint8), cv2.COLORMAP_JET)
    depth_img[render.object_id < 0] = 0
    depth_img = cv2.resize(depth_img, (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
    bottom = np.concatenate([depth_img, cv2.cvtColor(id_img, cv2.COLOR_GRAY2BGR)], axis=1)
    sheet = np.concatenate([np.concatenate([big, overlay], axis=1), bottom], axis=0)
    cv2.imwrite(path, sheet)
    print(f"preview: {path} ({inside.sum()} LiDAR points in the image; top: image | LiDAR overlay (jet: 0-40 m); "
          f"bottom: rendered depth | object-id boundaries)")


def _throughput_worker(args: tuple[int, int]) -> tuple[int, float, float]:
    """Render ``frames`` small-case frames in this process; returns (frames, start, end) wall times."""
    seed, frames = args
    rng = np.random.default_rng(seed)
    scene = generate_scene(rng)
    poses = [scene.sample_vehicle_pose(rng) for _ in range(frames)]
    camera = PinholeCamera.from_intrinsics(*RELLIS_K, RELLIS_D, 1920, 1200).scaled(384, 240)
    rays = camera.pixel_grid_rays()
    render_camera(scene, rays, poses[0] @ T_BASE_CAM)  # warm-up
    start = time.perf_counter()
    for i, T_world_base in enumerate(poses):
        render_camera(scene, rays, T_world_base @ T_BASE_CAM, np.random.default_rng(i))
        scan_lidar(scene, VLP32_ULTRA_PUCK, T_world_base @ T_BASE_LIDAR, np.random.default_rng(i))
    return frames, start, time.perf_counter()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--preview", default=None, help="write a preview sheet of the small case here")
    parser.add_argument("--skip-full", action="store_true")
    parser.add_argument("--processes", type=int, default=0, help="also measure small-case throughput in N processes")
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    scene = generate_scene(rng)
    print(f"generate_scene: {time.perf_counter() - t0:.2f} s, {len(scene.objects)} objects, "
          f"{len(scene.primitives)} primitives")
    poses = [scene.sample_vehicle_pose(rng) for _ in range(args.frames)]
    full_cam = PinholeCamera.from_intrinsics(*RELLIS_K, RELLIS_D, 1920, 1200)
    cases = [("small 384x240 + VLP-32C", full_cam.scaled(384, 240), VLP32_ULTRA_PUCK)]
    if not args.skip_full:
        cases.append(("full 1920x1200 + OS1-64", full_cam, OS1_64))
    for name, camera, model in cases:
        r = _run_case(scene, camera, model, poses)
        wall = r["wall_cam"] + r["wall_lidar"]
        cpu = r["cpu_cam"] + r["cpu_lidar"]
        print(f"{name}: {1.0 / wall:.2f} frames/s ({wall:.3f} s/frame wall: camera {r['wall_cam']:.3f} s, "
              f"LiDAR {r['wall_lidar']:.3f} s; CPU {cpu:.3f} s: camera {r['cpu_cam']:.3f}, LiDAR {r['cpu_lidar']:.3f}; "
              f"median of {len(poses)} poses)")
        if args.preview and camera.width == 384:
            _write_preview(args.preview, camera, r, 2)
    if args.processes > 0:
        from concurrent.futures import ProcessPoolExecutor

        frames = max(args.frames, 4) * 2
        with ProcessPoolExecutor(args.processes) as pool:
            results = list(pool.map(_throughput_worker, [(args.seed + k, frames) for k in range(args.processes)]))
        total = sum(r[0] for r in results)
        span = max(r[2] for r in results) - min(r[1] for r in results)
        print(f"small case in {args.processes} processes: {total / span:.2f} frames/s aggregate "
              f"({total} frames in {span:.1f} s)")


if __name__ == "__main__":
    main()
