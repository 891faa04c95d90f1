"""The optimiser and LR schedule of a range: LCCNet's milestones per epoch, and the warm-up plus cosine per step."""

from __future__ import annotations

import math

import pytest
import torch

from pipeline.config import StageRange, config_from_dict
from pipeline.errors import ConfigError
from pipeline.learn.schedule import cosine_factor, make_optimizer, make_scheduler


def test_the_cosine_factor_warms_up_linearly_then_falls_to_zero() -> None:
    total, warmup = 10, 2
    factors = [cosine_factor(k, total, warmup) for k in range(total + 1)]
    assert factors[:2] == [0.5, 1.0]
    for k in range(2, total + 1):
        assert factors[k] == pytest.approx(0.5 * (1 + math.cos(math.pi * (k - 2) / 8)), abs=1e-12)
    assert factors[-1] == pytest.approx(0.0, abs=1e-12) and cosine_factor(0, 5, 0) == 1.0


def _lrs(train: dict, steps_per_epoch: int, epochs: int) -> tuple[list[float], type, bool]:
    config = config_from_dict({"train": {"lr": 1e-3, **train}})
    stage = StageRange("r", 0.2, 2.0, epochs)
    optimizer = make_optimizer([torch.nn.Parameter(torch.zeros(1))], config)
    scheduler, per_step = make_scheduler(optimizer, stage, config, steps_per_epoch)
    seen = []
    for _ in range(epochs):
        for _ in range(steps_per_epoch):
            seen.append(optimizer.param_groups[0]["lr"])
            optimizer.step()
            if per_step:
                scheduler.step()
        if not per_step:
            scheduler.step()
    return seen, type(optimizer), per_step


def test_the_schedules_step_by_step() -> None:
    cosine, kind, per_step = _lrs({"optimizer": "adamw", "schedule": "cosine", "warmup_steps": 2}, 3, 2)
    assert kind is torch.optim.AdamW and per_step
    assert cosine == pytest.approx([1e-3 * cosine_factor(k, 6, 2) for k in range(6)])
    milestones, kind, per_step = _lrs({"lr_milestones": [1], "lr_gamma": 0.5}, 2, 3)
    assert kind is torch.optim.Adam and not per_step
    assert milestones == pytest.approx([1e-3, 1e-3, 5e-4, 5e-4, 5e-4, 5e-4])  # LCCNet's, once per epoch
    with pytest.raises(ConfigError, match="train.warmup_steps: 3 needs train.schedule: cosine"):
        config_from_dict({"train": {"warmup_steps": 3}})  # refused with the config, before any training


def test_the_train_key_names_the_optimiser_and_schedule_only_when_they_are_not_lccnets() -> None:
    from stages.train import specs

    default = specs(config_from_dict({}))[0].config["train"]
    assert not {"optimizer", "schedule", "warmup_steps"} & set(default)
    cosine = specs(config_from_dict({"train": {"schedule": "cosine", "warmup_steps": 5}}))[0].config["train"]
    assert cosine == {**default, "schedule": "cosine", "warmup_steps": 5}
