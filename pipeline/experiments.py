"""The paper's experiments as config variants run through the stage cache: Tables 3, 4 and 5 of the MPSCL paper.

An experiment is a list of rows; each row is a label and ``--set`` overrides applied on top of the current config.
Every variant runs ``evaluate`` (and whatever it needs) through the normal cache, so stages a variant shares with
another (the synthetic world, the ingest, a precompute with the same interpolation) are computed once, and an
interrupted experiment resumes where it stopped. The tables give, like the paper, mean absolute x, y, z (cm) and
roll, pitch, yaw (degrees) and their averages, always beside the no-correction baseline of the same perturbations.

- ``interpolation`` (Table 3): depth interpolation ``none``, ``linear``, ``avgpool``, ``maxpool``, ``nearest``, SCL off,
  each model on the widest range of the config (the paper's 150 cm / 20 deg in the default config).
- ``scl`` (Table 4): "original" (``interpolation: none``, SCL off), "MP" (max-pooling, SCL off) and "MPSCL"
  (max-pooling, SCL on), each model on its own range, every range of the config.
- ``subsample`` (Table 5): the chain from the widest range at subsampling rates 1, 2, 4 and 8 (MPSCL).

``--equal-samples`` (:func:`equal_sample_overrides`) trains the SCL variants on as many samples as the SCL-off ones.
A ``b^3`` step has ``b^2`` samples per training pair (``b = train.scl_batch_size``), so at the same epochs MPSCL sees
``b^2`` times the samples of MP (the paper's comparison). With the flag its epoch counts and LR milestones are
divided by ``b^2`` instead, which tells what the composition adds from what more samples add (and costs about the same
time on a CPU).

Deviation: the paper trains Table 3 only at 150/20; here its "widest range" follows the config (the tiny config's
widest is 50 cm / 5 deg), and every variant trains every range of the config (the chain and the SCL table need them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.config import Config

__all__ = ["EXPERIMENTS", "Row", "equal_sample_overrides", "rows_of"]


@dataclass(frozen=True)
class Row:
    label: str  # the table's row label
    overrides: tuple[str, ...]  # --set assignments on top of the current config


INTERPOLATIONS = ("none", "linear", "avgpool", "maxpool", "nearest")
SUBSAMPLE_RATES = (1, 2, 4, 8)


def _interpolation() -> list[Row]:
    return [Row(mode, (f"precompute.interpolation={mode}", "scl.enabled=false")) for mode in INTERPOLATIONS]


def _scl() -> list[Row]:
    return [
        Row("original", ("precompute.interpolation=none", "scl.enabled=false")),
        Row("MP", ("precompute.interpolation=maxpool", "scl.enabled=false")),
        Row("MPSCL", ("precompute.interpolation=maxpool", "scl.enabled=true")),
    ]


def _subsample() -> list[Row]:
    return [Row(f"rate {rate}", (f"precompute.subsample_rate={rate}", "precompute.interpolation=maxpool",
                                 "scl.enabled=true")) for rate in SUBSAMPLE_RATES]


EXPERIMENTS = {
    "interpolation": (_interpolation, "single"),  # (rows, which metrics: single-stage at the widest range)
    "scl": (_scl, "every"),  # single-stage, every range
    "subsample": (_subsample, "chain"),  # the chain from the widest range
}


def rows_of(name: str) -> list[Row]:
    """The variants of experiment ``name`` (a key of :data:`EXPERIMENTS`)."""
    return EXPERIMENTS[name][0]()


def equal_sample_overrides(config: Config) -> tuple[str, ...]:
    """``--set`` assignments that give an SCL training of ``config`` the samples of the SCL-off one: every epoch count
    (ranges and pretraining phases) and LR milestone divided by ``b^2`` (``b = train.scl_batch_size``), rounded up,
    at least 1; milestones that fall on the same epoch merge."""
    factor = config.train.scl_batch_size ** 2

    def epochs(n: int) -> int:
        return max(1, math.ceil(n / factor))

    def milestones(values: tuple[int, ...]) -> str:
        return "[" + ", ".join(str(m) for m in sorted({epochs(m) for m in values})) + "]"

    overrides = [f"train.lr_milestones={milestones(config.train.lr_milestones)}"]
    for i, stage in enumerate(config.stages):
        overrides.append(f"stages.{i}.epochs={epochs(stage.epochs)}")
        if stage.lr_milestones is not None:
            overrides.append(f"stages.{i}.lr_milestones={milestones(stage.lr_milestones)}")
    overrides += [f"train.pretrain.{i}.epochs={epochs(phase.epochs)}" for i, phase in enumerate(config.train.pretrain)]
    return tuple(overrides)
