"""Benchmark: real training steps of MPSCL, with and without the b^3 composition, and an offsets pretraining phase's
b^2 one (a script, not a test); also the GPU throughput script of the training issue (``--device cuda --steps 300``).

Each step is :func:`pipeline.learn.training.training_step` + backward + ``Adam.step``: fresh perturbations, the depth
images
projected on the device at the native camera and interpolated (max-pooling), LCCNet forward, LCCNet's losses and, with
SCL, the two supervised contrastive terms. Frames are synthetic (random RGB, a random cloud of 30,000 points in front of
the camera: the work per step does not depend on what the pixels show), on RELLIS-3D's camera at the native size.

Sizes: ``tiny`` (configs/tiny.yaml: input 96x160, width 0.25, stride 16, native 384x240; b = 2, or batch 16 without
SCL) and ``default`` (configs/default.yaml: LCCNet's 256x512, width 1.0, stride 32, native 1920x1200; b = 4, i.e. 64
samples per step, or batch ``--default-batch`` without SCL). Samples per step: ``b^3`` with SCL, ``b^2`` in an offsets
pretraining phase with SCL (no rotation: b pairs x b translations, the first range's offsets), the batch without.
Prints samples/s (median of the timed steps, after ``--warmup`` steps) and, on CUDA, the peak GPU memory.

    .venv/bin/python tests/benchmarks/bench_training.py [--sizes tiny,default] [--steps 20] [--device cpu|cuda]
        [--mixed-precision]  # CUDA autocast (bfloat16) for the forward pass
        [--overlap]  # each row also with the depth rendering overlapped (train.overlap_rendering), 1 and 2 threads
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from pipeline.config import load_config
from pipeline.learn.model.lccnet import LCCNet
from pipeline.learn.training import FrameSet, StepNetwork, prepare_step, prepared_steps, training_step
from pipeline.synth.rig import rellis_camera

REPO = Path(__file__).resolve().parents[2]
NATIVE = {"tiny": (384, 240), "default": (1920, 1200)}
POINTS = 30_000


def frames(config, native: tuple[int, int], n: int, rng: np.random.Generator) -> FrameSet:
    h, w = config.precompute.input_height, config.precompute.input_width
    camera = rellis_camera(*native)
    xyz = rng.uniform([-15, -3, 2], [15, 3, 40], size=(n * POINTS, 3)).astype(np.float32)
    return FrameSet(
        rgb=torch.from_numpy(rng.random((n, 3, h, w), dtype=np.float32)),
        points=torch.from_numpy(xyz),
        offsets=np.arange(n + 1, dtype=np.int64) * POINTS,
        K=torch.from_numpy(np.repeat(camera.K[None], n, 0)),
        D=torch.from_numpy(np.repeat(camera.D[None], n, 0)),
        native_size=native,
        rows=np.arange(n),
    )


def bench(size: str, mode: str, args, device: torch.device, overlap: bool = False) -> float:
    """One row: ``mode`` is ``b^3`` (a range with SCL), ``b^2`` (an offsets pretraining phase with SCL) or ``none``;
    ``overlap``: the next step's depth images rendered on a worker thread (``train.overlap_rendering``). Returns
    samples/s: the timed steps' wall time (with the overlap a step's own time is not separable)."""
    name = "tiny.yaml" if size == "tiny" else "default.yaml"
    config = load_config(REPO / "configs" / name)
    batch = config.train.batch_size if size == "tiny" else args.default_batch
    scl = mode != "none"
    config = replace(config, scl=replace(config.scl, enabled=scl), train=replace(config.train, batch_size=batch))
    b = config.train.scl_batch_size
    per_step = {"b^3": b**3, "b^2": b**2, "none": batch}[mode]
    pairs = b if scl else batch
    rng = np.random.default_rng(0)
    data = frames(config, NATIVE[size], max(pairs, 4), rng)
    model = LCCNet.from_config(config).to(device)
    network = StepNetwork(model, config.scl.feature_layer, config.scl.projection_dim)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.train.lr)
    generator = torch.Generator().manual_seed(0)
    stage = config.stages[0]
    if mode == "b^2":
        stage = replace(stage, name="phase", max_rotation_deg=0.0)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    batches = [rng.choice(len(data), size=pairs, replace=False) for _ in range(args.warmup + args.steps)]
    steps = prepared_steps(batches, lambda items: prepare_step(data, items, stage, config, generator, device), overlap)
    for step, (items, inputs) in enumerate(steps):
        if step == args.warmup:
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            t0 = time.perf_counter()
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=args.mixed_precision and device.type == "cuda"):
            loss, _ = training_step(network, data, items, stage, config, generator, device, inputs=inputs)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    sec = (time.perf_counter() - t0) / args.steps
    memory = (
        f", peak GPU memory {torch.cuda.max_memory_allocated(device) / 2**20:.0f} MiB" if device.type == "cuda" else ""
    )
    label = {"b^3": f"b^3, b={b}", "b^2": f"phase b^2, b={b}", "none": f"batch {batch}, no SCL"}[mode]
    label += ", overlapped" if overlap else ""
    print(f"  {size:7s} {label:30s} {per_step:4d} samples/step  {1e3 * sec:8.1f} ms/step  "
          f"{per_step / sec:8.1f} samples/s{memory}", flush=True)
    return per_step / sec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="tiny,default")
    parser.add_argument("--steps", type=int, default=None, help="timed steps (default: 20 tiny, 3 default on CPU)")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--default-batch", type=int, default=16, help="batch of the default size without SCL")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1: robust on a shared machine)")
    parser.add_argument("--mixed-precision", action="store_true")
    parser.add_argument("--overlap", action="store_true",
                        help="also each row with train.overlap_rendering, and the ratio (tiny: at 1 and 2 threads)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    steps = args.steps
    print(f"training steps on {device} ({torch.get_num_threads()} CPU threads)")
    for size in args.sizes.split(","):
        args.steps = steps if steps is not None else (20 if size == "tiny" or device.type == "cuda" else 3)
        for threads in sorted({args.threads, 2} if args.overlap and device.type == "cpu" else {args.threads}):
            torch.set_num_threads(threads)
            print(f" {threads} CPU thread(s)")
            for mode in ("b^3", "b^2", "none"):
                plain = bench(size, mode, args, device)
                if args.overlap:
                    print(f"    overlapped / plain: {bench(size, mode, args, device, overlap=True) / plain:.2f}")


if __name__ == "__main__":
    main()
