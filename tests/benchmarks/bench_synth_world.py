"""Benchmark of the synthetic world's content and cost: how near the camera's LiDAR points are, and seconds per frame.

For each variant of the world (today's; ``synth.near_objects``; that plus ``synth.compact_sequences``), in one run:

- **median in-view depth**: the Velodyne (32 beams, ``lidar: vel``) points that project into the camera image
  (camera z, metres, with the sequence's true ``T_cam_vel``), over every camera frame of the sequences;
- **fraction nearer than 15 m** (and than 8 m) of those points;
- **render seconds per camera frame**: generating each sequence's scene, every LiDAR scan it records (the lead scans
  before the first image included) and every camera image, in this one process, divided by the camera frames. Files
  are not written; ``--write`` also times ``write_world`` (files, previews, joblib workers) of each variant.

Run:  .venv/bin/python tests/benchmarks/bench_synth_world.py [--sequences 6] [--frames 6] [--near 40]
                                                              [--width 384 --height 240] [--lidar vel|both] [--write]

Figures depend on the seed and the machine; compare variants within one run only.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline.config import SynthConfig
from pipeline.synth.dataset import default_jobs, plan_sequence, write_world
from pipeline.synth.sensors import LIDAR_MODELS, render_camera, scan_lidar


def _measure(synth: SynthConfig) -> dict:
    """In-view Velodyne depths (camera z) of every camera frame, and the seconds spent rendering."""
    depths, frames, seconds, objects = [], 0, 0.0, 0
    lidars = ("os1", "vel") if synth.lidar == "both" else (synth.lidar,)
    for seq in range(synth.sequences):
        t0 = time.process_time()
        plan = plan_sequence(synth, seq)
        rays = plan.camera.pixel_grid_rays()
        objects += len(plan.scene.objects)
        for slot in plan.slots:
            rng = np.random.default_rng([synth.seed, seq, slot.scan_index])
            T_world = {"os1": slot.T_world_os1, "vel": slot.T_world_os1 @ plan.rig.T_os1_vel}
            scans = {lidar: scan_lidar(plan.scene, LIDAR_MODELS[lidar], T_world[lidar], rng) for lidar in lidars}
            if slot.image_index is None:
                continue
            render_camera(plan.scene, rays, slot.T_world_os1 @ plan.rig.T_os1_cam, rng)
            frames += 1
            if "vel" in scans:
                t1 = time.process_time()
                points = scans["vel"].points[:, :3].astype(np.float64)
                p_cam = points @ plan.rig.T_cam_vel[:3, :3].T + plan.rig.T_cam_vel[:3, 3]
                uv, z = plan.camera.project(p_cam)
                depths.append(z[plan.camera.in_view_mask(uv, z)])
                t0 += time.process_time() - t1  # the statistics are not rendering
        seconds += time.process_time() - t0
    z = np.concatenate(depths) if depths else np.zeros(0)
    return {"frames": frames, "seconds": seconds, "depth": z, "objects": objects / synth.sequences}


def _time_write(synth: SynthConfig, jobs: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_world(Path(tmp) / "world", synth, jobs=jobs)
        return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sequences", type=int, default=6)
    parser.add_argument("--frames", type=int, default=6, help="camera frames per sequence")
    parser.add_argument("--near", type=float, default=40.0, help="synth.near_objects of the near variants")
    parser.add_argument("--width", type=int, default=384)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--lidar", choices=["vel", "both"], default="vel")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true", help="also time write_world (files, joblib workers)")
    parser.add_argument("--jobs", type=int, default=default_jobs(), help="write_world's workers (--write)")
    args = parser.parse_args()

    base = SynthConfig(seed=args.seed, sequences=args.sequences, frames=args.frames, drives=0, lidar=args.lidar,
                       width=args.width, height=args.height)
    variants = {
        "today": base,
        f"near_objects {args.near:g}": replace(base, near_objects=args.near),
        f"near_objects {args.near:g} + compact": replace(base, near_objects=args.near, compact_sequences=True),
    }
    print(f"{args.sequences} sequences x {args.frames} frames, {args.width}x{args.height}, lidar {args.lidar}; "
          f"depth: Velodyne points in the camera view (camera z); seconds: CPU, one process")
    results = {name: _measure(synth) for name, synth in variants.items()}
    print(f"{'world':<28} {'median m':>8} {'< 15 m':>7} {'< 8 m':>6} {'> 80 m':>6} {'pts/frame':>9} "
          f"{'objects':>7} {'s/frame':>7}")
    for name, r in results.items():
        z = r["depth"]
        print(f"{name:<28} {np.median(z):8.1f} {np.mean(z < 15):7.1%} {np.mean(z < 8):6.1%} {np.mean(z > 80):6.1%} "
              f"{z.size / r['frames']:9.0f} {r['objects']:7.0f} {r['seconds'] / r['frames']:7.3f}")
    if args.write:
        for name, synth in variants.items():
            wall = _time_write(synth, args.jobs)
            print(f"write_world {name}: {wall:.1f} s wall with {args.jobs} jobs, "
                  f"{wall / (args.sequences * args.frames):.3f} s per frame")


if __name__ == "__main__":
    main()
