"""Multi-process training under ``torchrun``: the process group, who writes, and how a step's pairs are shared out.

``torchrun --nproc_per_node N calibpipe train ...`` starts N copies of the command with ``RANK``, ``WORLD_SIZE``,
``LOCAL_RANK``, ``MASTER_ADDR`` and ``MASTER_PORT`` set. calibpipe then:

- joins one process group (:func:`context`): ``nccl`` when the training device is CUDA, else ``gloo`` (CPU);
- runs every stage but the training ones once, on whichever rank takes its cache lock first (the others wait on the
  lock and reuse the result, the cache's ordinary behaviour);
- runs each training stage on all ranks together (:attr:`pipeline.workflow.runner.StageSpec.distributed`): rank 0
holds the
  cache lock and prepares the stage's ``.partial`` folder, the others wait for it at a barrier and train with it;
  only rank 0 writes (checkpoints, metrics, curves, the model), and the others return once rank 0 has committed;
- wraps the network in :class:`torch.nn.parallel.DistributedDataParallel`, which averages the gradients of every
  step over the ranks; every rank draws the same shuffled order of training pairs each epoch (one seeded generator)
  and takes its own block of ``step_size`` pairs of each step (:func:`shard`: disjoint over the ranks, the
  distributed-sampler contract without a ``DataLoader``), so a step trains on ``world_size`` times the pairs;
  perturbations are drawn per rank (a second generator seeded with the rank).

Outside ``torchrun`` (``WORLD_SIZE`` unset or 1) everything here is a no-op and a single process trains alone.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist

__all__ = ["Context", "context", "trains_on_cuda", "barrier", "steps_per_epoch", "shard", "average"]


@dataclass(frozen=True)
class Context:
    rank: int  # this process, 0 .. world_size - 1
    world_size: int  # processes training together (1: not distributed)
    local_rank: int  # this process's index on its machine (its CUDA device)

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_writer(self) -> bool:
        """Rank 0 alone writes files."""
        return self.rank == 0


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name)
    return int(value) if value not in (None, "") else default


def context(cuda: bool = False) -> Context:
    """This process's place in the ``torchrun`` job, joining the process group the first time (``nccl`` for a CUDA
    training device, ``gloo`` otherwise)."""
    world_size = _env_int("WORLD_SIZE", 1)
    ctx = Context(_env_int("RANK", 0), world_size, _env_int("LOCAL_RANK", 0))
    if ctx.enabled and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if cuda else "gloo", rank=ctx.rank, world_size=ctx.world_size)
    return ctx


def trains_on_cuda(config) -> bool:
    """Whether ``config`` trains on CUDA here (``train.device`` auto or cuda, and a CUDA device exists): the process
    group's backend follows it."""
    return config.train.device in ("auto", "cuda") and torch.cuda.is_available()


def barrier() -> None:
    """Wait for every rank (nothing to wait for outside ``torchrun``)."""
    if dist.is_available() and dist.is_initialized():
        dist.barrier()


def steps_per_epoch(pairs: int, step_size: int, ctx: Context) -> int:
    """Steps of one epoch when every rank takes ``step_size`` pairs a step (at least one)."""
    return max(1, pairs // (step_size * ctx.world_size))


def shard(order: np.ndarray, step: int, step_size: int, ctx: Context) -> np.ndarray:
    """This rank's pairs of step ``step``: the ``rank``-th of the step's ``world_size`` consecutive blocks of
    ``step_size`` in the epoch's shared order, so the ranks of an epoch see disjoint pairs (the whole block when
    alone)."""
    start = (step * ctx.world_size + ctx.rank) * step_size
    return order[start : start + step_size]


def average(value: float, ctx: Context) -> float:
    """The mean of a per-rank number over the ranks (the logged losses)."""
    if not ctx.enabled:
        return value
    tensor = torch.tensor([value], dtype=torch.float64)
    dist.all_reduce(tensor)
    return float(tensor.item()) / ctx.world_size
