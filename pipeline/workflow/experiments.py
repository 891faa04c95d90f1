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

``--equal-samples`` (:func:`equal_sample_overrides`) trains the SCL variants on as many distinct samples as the
SCL-off ones. A ``b^3`` step has ``b^2`` samples per training pair (``b = train.scl_batch_size``), so at the same
epochs MPSCL sees ``b^2`` times the samples of MP (the paper's comparison). With the flag its epoch counts and LR
milestones are divided by ``b^2`` instead (by ``b`` in an offsets pretraining phase, whose step composes ``b``
translations per pair, no rotation), which tells what the composition adds from what more samples add.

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
    """``--set`` assignments that give an SCL training of ``config`` as many distinct samples as the SCL-off one.

    A ``b^3`` step (``b = train.scl_batch_size``) has ``b^2`` distinct samples per training pair, so each range's
    epochs are divided by ``b^2``. A pretraining phase has no rotation: its step composes ``b`` samples per pair (one
    per translation, :func:`pipeline.learn.composition.compose` with one rotation), and its epochs are divided by ``b``.
    Epochs round up (at least 1); so do LR milestones, which are then kept below the epoch count (a milestone at or
    past the last epoch would never fire; for the phases' shared schedule, the longest phase's) and keep their
    repeats (``MultiStepLR`` decays once per repeat). Every range gets its own milestones (its effective schedule,
    :func:`pipeline.learn.schedule.lr_schedule`, scaled); ``train.lr_milestones`` then holds the phases' schedule."""
    b = config.train.scl_batch_size

    def scaled(n: int, factor: int) -> int:
        return max(1, math.ceil(n / factor))

    def milestones(values: tuple[int, ...], factor: int, epochs: int) -> str:
        return "[" + ", ".join(str(min(math.ceil(m / factor), epochs - 1)) for m in sorted(values)) + "]"

    train = config.train
    phase_epochs = [scaled(phase.epochs, b) for phase in train.pretrain]
    overrides = [f"train.lr_milestones={milestones(train.lr_milestones, b, max(phase_epochs, default=1))}"]
    for i, stage in enumerate(config.stages):
        epochs = scaled(stage.epochs, b * b)
        own = train.lr_milestones if stage.lr_milestones is None else stage.lr_milestones
        overrides += [f"stages.{i}.epochs={epochs}", f"stages.{i}.lr_milestones={milestones(own, b * b, epochs)}"]
    overrides += [f"train.pretrain.{i}.epochs={epochs}" for i, epochs in enumerate(phase_epochs)]
    return tuple(overrides)
