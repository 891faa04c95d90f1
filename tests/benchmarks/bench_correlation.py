"""Benchmark of :mod:`pipeline.learn.model`: the correlation layer, and LCCNet training steps (a script, not a test).

Correlation, ``d = 4`` (81 channels), float32, at LCCNet's sizes: ``B=8, C=512, 8x16`` (stride 32 of 256x512) and
``B=8, C=256, 16x32`` (stride 16). Variants:

(a) ``pipeline.learn.model.correlation``: 9 batched row products + a strided diagonal view, custom backward;
(b) the straightforward baseline: pad ``f2`` once, a Python loop over the 81 shifted slices
    ``(f1 * f2p[..., i:i+H, j:j+W]).mean(1)``, ``torch.stack``, autograd backward;
(c) one ``F.unfold`` of ``f2`` into all 81 neighbourhoods (``B x C x 81 x H x W``), multiply, mean.

Time: forward and backward (``out.backward(g)``) separately, in blocks of consecutive runs after a pause and two
warm-up calls, the blocks of all variants alternating over several passes; median (and best).

Memory, two measures (``tracemalloc`` and the torch profiler do not see torch's CPU allocations reliably):
- *kept for backward*: bytes of the distinct storages autograd saves between forward and backward, counted with
  ``torch.autograd.graph.saved_tensors_hooks`` (each storage once, by data pointer), minus the two inputs, which the
  encoders keep alive anyway. Exact, deterministic, independent of the allocator.
- *peak*: on CUDA ``torch.cuda.max_memory_allocated`` minus the memory allocated before the call; on CPU the growth
  of the peak resident set over one forward+backward in a **fresh subprocess per variant**: one call on a tiny
  input first (pages in the code and starts autograd's worker, which would otherwise count), inputs created,
  then the kernel's high-water mark reset to the current RSS (``/proc/self/clear_refs`` = 5) and ``VmHWM`` read
  after the call (``ru_maxrss`` cannot be used alone: a child inherits its parent's across fork + exec). This
  includes temporaries and the allocator's behaviour (glibc may serve part of a call from memory freed earlier, so
  it is a lower bound of the true transient demand, rounded to pages).

Model: forward + backward + ``Adam.step`` of :class:`~pipeline.learn.model.LCCNet` (SmoothL1 on the translation and
``1 - |<q, q_gt>|`` on the quaternion against random targets; the loss costs nothing next to the network) at the
tiny config (96x160, width 0.25, stride 16, batch 16) and at LCCNet's default (256x512, width 1.0, stride 32,
batch 4), in samples/s; plus the share of the correlation layer in each step.

    .venv/bin/python tests/benchmarks/bench_correlation.py [--runs 10] [--passes 3] [--threads 2] [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.config import ModelConfig
from pipeline.learn.model import LCCNet, correlation

D = 4
CASES = [(8, 512, 8, 16), (8, 256, 16, 32)]


def loop81(f1: torch.Tensor, f2: torch.Tensor, d: int = D) -> torch.Tensor:
    """(b) The straightforward loop over the (2d+1)^2 displacements."""
    _, _, h, w = f1.shape
    f2p = F.pad(f2, (d, d, d, d))
    k = 2 * d + 1
    return torch.stack([(f1 * f2p[:, :, i : i + h, j : j + w]).mean(1) for i in range(k) for j in range(k)], 1)


def unfold81(f1: torch.Tensor, f2: torch.Tensor, d: int = D) -> torch.Tensor:
    """(c) One unfold of all neighbourhoods."""
    b, c, h, w = f1.shape
    k = 2 * d + 1
    cols = F.unfold(f2, k, padding=d).view(b, c, k * k, h, w)
    return (f1.unsqueeze(2) * cols).mean(1)


VARIANTS = {
    "a": ("pipeline.learn.model.correlation", lambda f1, f2: correlation(f1, f2, D)),
    "b": ("loop over 81 slices (baseline)", loop81),
    "c": ("one F.unfold", unfold81),
}


def make_inputs(case, device, seed=0):
    gen = torch.Generator().manual_seed(seed)
    b, c, h, w = case
    f1 = torch.randn(b, c, h, w, generator=gen).to(device).requires_grad_()
    f2 = torch.randn(b, c, h, w, generator=gen).to(device).requires_grad_()
    g = torch.randn(b, (2 * D + 1) ** 2, h, w, generator=gen).to(device)
    return f1, f2, g


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def saved_bytes(fn, f1, f2) -> int:
    """Bytes of distinct storages autograd keeps for backward, excluding the inputs' storages."""
    storages: dict[int, int] = {}

    def pack(t: torch.Tensor):
        s = t.untyped_storage()
        storages[s.data_ptr()] = s.nbytes()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        out = fn(f1, f2)
    inputs = {f1.untyped_storage().data_ptr(), f2.untyped_storage().data_ptr()}
    del out
    return sum(n for p, n in storages.items() if p not in inputs)


def peak_child(variant: str, case: list[int], device: str, threads: int) -> None:
    """Subprocess entry: print the peak extra memory (bytes) of one forward+backward."""
    torch.set_num_threads(threads)
    dev = torch.device(device)
    fn = VARIANTS[variant][1]
    w1, w2, wg = make_inputs((1, 8, 4, 4), dev, seed=1)  # page in the code paths (and autograd's worker) first
    fn(w1, w2).backward(wg)
    del w1, w2, wg
    f1, f2, g = make_inputs(tuple(case), dev)
    if dev.type == "cuda":
        sync(dev)
        torch.cuda.reset_peak_memory_stats(dev)
        base = torch.cuda.memory_allocated(dev)
        fn(f1, f2).backward(g)
        sync(dev)
        peak = torch.cuda.max_memory_allocated(dev) - base
    else:
        before = _reset_high_water_mark()
        fn(f1, f2).backward(g)
        peak = _high_water_mark() - before
    print(json.dumps({"peak": peak}))


def _status_kb(field: str) -> int | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_high_water_mark() -> int:
    """Reset the peak-RSS mark to the current RSS (Linux ``clear_refs`` 5) and return the baseline in bytes.
    Not ``ru_maxrss`` alone: on Linux a child inherits its parent's ``ru_maxrss`` across fork + exec."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return 1024 * (_status_kb("VmRSS") or 0)
    except OSError:
        return _high_water_mark()


def _high_water_mark() -> int:
    hwm = _status_kb("VmHWM")
    return 1024 * (hwm if hwm is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def measure_peak(variant, case, device, threads) -> int:
    cmd = [sys.executable, __file__, "--_peak", variant, *map(str, case), "--device", str(device),
           "--threads", str(threads)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return int(json.loads(out.strip().splitlines()[-1])["peak"])


def time_blocks(cases: dict, runs: int, passes: int, device) -> dict[str, np.ndarray]:
    """Seconds per call of each case: ``passes`` x (pause, 2 warm-up calls, ``runs`` timed calls)."""
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(passes):
        for k, f in cases.items():
            time.sleep(0.3)  # let spinning worker threads of the previous block stop
            f()
            f()
            sync(device)
            for _ in range(runs):
                t0 = time.perf_counter()
                f()
                sync(device)
                times[k].append(time.perf_counter() - t0)
    return {k: np.asarray(v) for k, v in times.items()}


def bench_correlation(args, device) -> None:
    for case in CASES:
        f1, f2, g = make_inputs(case, device)
        ref = loop81(f1, f2)
        for key in ("a", "c"):
            err = (VARIANTS[key][1](f1, f2) - ref).abs().max().item()
            assert err < 1e-4, f"variant {key} disagrees with the loop by {err}"
        outs = {}

        def fwd(key):
            return lambda: outs.__setitem__(key, VARIANTS[key][1](f1, f2))

        def fwd_bwd(key):
            return lambda: VARIANTS[key][1](f1, f2).backward(g)

        t_f = time_blocks({k: fwd(k) for k in VARIANTS}, args.runs, args.passes, device)
        t_fb = time_blocks({k: fwd_bwd(k) for k in VARIANTS}, args.runs, args.passes, device)
        b, c, h, w = case
        print(f"\ncorrelation d={D}, B={b}, C={c}, {h}x{w} ({device}):")
        med = {}
        for k, (name, fn) in VARIANTS.items():
            mf = 1e3 * float(np.median(t_f[k]))
            mfb = 1e3 * float(np.median(t_fb[k]))
            med[k] = (mf, mfb)
            kept = saved_bytes(fn, f1, f2)
            peak = measure_peak(k, case, device, args.threads)
            print(f"  ({k}) {name:<32s} fwd {mf:8.2f} ms  fwd+bwd {mfb:8.2f} ms (best {1e3 * t_fb[k].min():.2f})"
                  f"  kept for backward {kept / 2**20:7.2f} MiB  peak {peak / 2**20:7.1f} MiB")
        for k in ("b", "c"):
            print(f"  ({k})/(a): fwd {med[k][0] / med['a'][0]:.1f}x, fwd+bwd {med[k][1] / med['a'][1]:.1f}x")


def bench_model(args, device) -> None:
    configs = [
        ("tiny: 96x160, width 0.25, stride 16, batch 16", (96, 160), 0.25, 16, 16, max(3, args.runs)),
        ("default: 256x512, width 1.0, stride 32, batch 4", (256, 512), 1.0, 32, 4, max(2, args.runs // 3)),
    ]
    for name, size, width, stride, batch, steps in configs:
        torch.manual_seed(0)
        model = LCCNet(ModelConfig(width_multiplier=width), size, feature_stride=stride).to(device).train()
        params = sum(p.numel() for p in model.parameters())
        opt = torch.optim.Adam(model.parameters(), lr=3e-4, weight_decay=5e-6)
        gen = torch.Generator().manual_seed(1)
        rgb = torch.rand(batch, 3, *size, generator=gen).to(device)
        depth = (torch.rand(batch, 1, *size, generator=gen) * (torch.rand(batch, 1, *size, generator=gen) < 0.1)).to(
            device
        )
        t_gt = torch.randn(batch, 3, generator=gen).to(device)
        q_gt = F.normalize(torch.randn(batch, 4, generator=gen), dim=1).to(device)

        def step():
            out = model(rgb, depth)
            loss = (
                F.smooth_l1_loss(out["translation"], t_gt) + (1 - (out["quaternion_xyzw"] * q_gt).sum(1).abs()).mean()
            )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        times = time_blocks({"step": step}, steps, 1, device)["step"]
        sec = float(np.median(times))
        fmap = model.feature_map_size
        c = model.rgb_encoder.out_channels
        f1, f2, _ = (t.detach() for t in make_inputs((batch, c, *fmap), device))
        f1.requires_grad_()
        f2.requires_grad_()
        g = torch.randn(batch, (2 * D + 1) ** 2, *fmap, device=device)
        t_corr = float(np.median(time_blocks({"c": lambda: correlation(f1, f2, D).backward(g)}, 10, 1, device)["c"]))
        print(f"\nLCCNet training step, {name} ({device}): {params:,} parameters")
        print(
            f"  {1e3 * sec:8.1f} ms/step (best {1e3 * times.min():.1f}) = {batch / sec:7.2f} samples/s; "
            f"correlation fwd+bwd ({batch}x{c}x{fmap[0]}x{fmap[1]}) {1e3 * t_corr:.2f} ms = {100 * t_corr / sec:.1f} % "
            f"of the step"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=10, help="timed calls per block")
    parser.add_argument("--passes", type=int, default=3, help="blocks per variant (correlation)")
    parser.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1), help="torch CPU threads")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--skip-model", action="store_true", help="only the correlation layer")
    parser.add_argument("--_peak", nargs=5, metavar=("VARIANT", "B", "C", "H", "W"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._peak:
        peak_child(args._peak[0], [int(v) for v in args._peak[1:]], args.device, args.threads)
        return
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    where = torch.cuda.get_device_name(device) if device.type == "cuda" else f"{os.cpu_count()} CPUs"
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {where}; "
          f"load average {os.getloadavg()[0]:.2f}")
    bench_correlation(args, device)
    if not args.skip_model:
        bench_model(args, device)
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
