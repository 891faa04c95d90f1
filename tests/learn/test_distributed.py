"""``torchrun --nproc_per_node 2 calibpipe train``: two CPU processes (gloo) train one range together into one
valid cache entry; the helpers that share out the pairs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.learn.distributed import Context, shard, steps_per_epoch
from pipeline.learn.model_file import load_model

SMALL = ["synth.sequences=3", "synth.frames=6", "synth.drives=0", "synth.width=192", "synth.height=120",
         "precompute.input_height=48", "precompute.input_width=80", "model.width_multiplier=0.125",
         "stages.0.epochs=2", "train.threads=1", "train.device=cpu"]


def test_ranks_take_disjoint_blocks_of_the_shared_order():
    order = np.arange(20)
    blocks = [shard(order, step, 3, Context(rank, 2, rank)) for step in range(3) for rank in range(2)]
    assert np.array_equal(np.concatenate(blocks), np.arange(18))
    assert np.array_equal(shard(order, 1, 4, Context(0, 1, 0)), [4, 5, 6, 7])
    assert steps_per_epoch(20, 3, Context(0, 2, 0)) == 3 and steps_per_epoch(2, 3, Context(0, 2, 0)) == 1


@pytest.mark.slow
def test_torchrun_two_cpu_processes_train_one_valid_model(tmp_path: Path):
    workdir = tmp_path / "work"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m", "pipeline",
               "-q", "--config", "tiny", "--workdir", str(workdir)]
    for assignment in SMALL:
        command += ["--set", assignment]
    command += ["train", "--stage", "50cm_5deg"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=Path(__file__).parents[2])
    assert done.returncode == 0, done.stderr[-3000:]
    entries = [p for p in (workdir / "train").iterdir() if p.is_dir() and not p.name.endswith(".partial")]
    assert len(entries) == 1 and not list((workdir / "train").glob("*.partial"))
    manifest = json.loads((entries[0] / "manifest.json").read_text())
    assert manifest["result"]["processes"] == 2 and manifest["stage"] == "train.50cm_5deg"
    history = [json.loads(line) for line in (entries[0] / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in history] == [1, 2] and all(np.isfinite(r["loss"]) for r in history)
    model = load_model(entries[0] / "model.pt", torch.device("cpu"))
    out = model.network(torch.rand(2, 3, 48, 80), torch.rand(2, 1, 48, 80))
    assert torch.isfinite(out["translation"]).all() and torch.allclose(
        out["quaternion_xyzw"].norm(dim=1), torch.ones(2)
    )
