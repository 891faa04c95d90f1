"""The optimiser and the learning-rate schedule of one training range.

``train.optimizer``: ``adam`` (LCCNet's: Adam with L2 ``weight_decay``) or ``adamw`` (decoupled weight decay).
``train.schedule``:

- ``milestones`` (LCCNet's): the LR is multiplied by ``lr_gamma`` at each of the range's ``lr_milestones`` epochs
  (:func:`lr_schedule`), stepped once per epoch (``warmup_steps`` must be 0: the config refuses it);
- ``cosine``: stepped once per optimiser step ``k`` (0-based) of the range's ``K = steps_per_epoch * epochs``, the
  factor on ``train.lr`` is :func:`cosine_factor`: a linear warm-up ``(k + 1) / W`` over the first ``W =
  warmup_steps`` steps, then a cosine from 1 to 0 over the rest, ``0.5 * (1 + cos(pi * (k - W) / (K - W)))``.

Each range has its own schedule (each range is its own training).
"""

from __future__ import annotations

import math

import torch

from pipeline.config import Config, StageRange

__all__ = ["lr_schedule", "cosine_factor", "make_optimizer", "make_scheduler"]


def cosine_factor(step: int, total_steps: int, warmup_steps: int) -> float:
    """The factor on the base LR at optimiser step ``step`` of ``total_steps`` (module docstring)."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    remaining = max(total_steps - warmup_steps, 1)
    return 0.5 * (1.0 + math.cos(math.pi * min(step - warmup_steps, remaining) / remaining))


def lr_schedule(stage: StageRange, config: Config) -> tuple[tuple[int, ...], float]:
    """The range's LR milestones (epochs) and decay factor: its own where it gives them, else ``train``'s."""
    t = config.train
    return (t.lr_milestones if stage.lr_milestones is None else stage.lr_milestones,
            t.lr_gamma if stage.lr_gamma is None else stage.lr_gamma)


def make_optimizer(parameters, config: Config) -> torch.optim.Optimizer:
    """Adam or AdamW at ``train.lr`` with ``train.weight_decay``."""
    kind = torch.optim.AdamW if config.train.optimizer == "adamw" else torch.optim.Adam
    return kind(parameters, lr=config.train.lr, weight_decay=config.train.weight_decay)


def make_scheduler(optimizer: torch.optim.Optimizer, stage: StageRange, config: Config,
                   steps_per_epoch: int) -> tuple[torch.optim.lr_scheduler.LRScheduler, bool]:
    """The range's scheduler and whether it steps after every optimiser step (True) or every epoch (False)."""
    t = config.train
    if t.schedule == "cosine":
        total = steps_per_epoch * stage.epochs
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda k: cosine_factor(k, total, t.warmup_steps)), True
    milestones, gamma = lr_schedule(stage, config)
    return torch.optim.lr_scheduler.MultiStepLR(optimizer, list(milestones), gamma), False
