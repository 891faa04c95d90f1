"""The paper's experiments as config variants run through the stage cache: Tables 2 to 6 of the MPSCL paper.

An experiment describes itself: its name (the command's NAME), a few words on what it compares (the command's help), the
paper's table number where the paper has one (``None``: our figures are printed alone; where it is a number,
``paper_tables.yaml`` holds what the paper prints under the experiment's name), the stage it scores and the metrics file
of that stage it reads. Its rows are each a label and ``--set`` overrides applied on top of the current config, and the
paper's row it is printed beside. Every variant runs the experiment's stage (and whatever it needs) through the normal
cache, so stages a variant shares with another (the synthetic world, the ingest, a precompute with the same
interpolation, a range trained with the same settings, in this experiment or another) are computed once, and an
interrupted experiment resumes where it stopped. The tables give, like the paper, mean absolute x, y, z (cm) and roll,
pitch, yaw (degrees) and their averages, always beside the no-correction baseline of the same perturbations. "original"
is LCCNet's input (``precompute.interpolation: none``) with SCL off, trained with the config's recipe.

- ``channels`` (Table 2): the original model's chain on the 64-beam Ouster against the 32-beam Velodyne.
- ``interpolation`` (Table 3): depth interpolation ``none`` (original), ``linear``, ``avgpool``, ``maxpool``,
  ``nearest``, SCL off, each a single-stage model on the widest range of the config alone.
- ``scl`` (Table 4): original, MP (max-pooling, SCL off) and MPSCL (max-pooling, SCL on), each model on its own range,
  every range of the config.
- ``chain`` (Table 5): the chain from the widest range, the original LCCNet recipe against MPSCL (the paper's other
  references, RegNet and CalibDNN, are printed from the paper only: they are not implemented here).
- ``subsample`` (Table 6): the chain from the widest range at subsampling rates 1, 2, 4 and 8, LCCNet and MPSCL (rate
  1 is the chain experiment's pair, so it comes from the cache when that ran).

``--equal-samples`` (:func:`equal_sample_overrides`) trains the SCL variants on as many distinct samples as the
SCL-off ones. A ``b^3`` step has ``b^2`` samples per training pair (``b = train.scl_batch_size``), so at the same
epochs MPSCL sees ``b^2`` times the samples of MP (the paper's comparison). With the flag its epoch counts and LR
milestones are divided by ``b^2`` instead (by ``b`` in an offsets pretraining phase, whose step composes ``b``
translations per pair, no rotation), which tells what the composition adds from what more samples add.

Deviations: the paper's ranges are 150/20 to 10/1; here they are the config's (the paper's in ``default``, 100/10 to
20/2 in ``cpu-bench``), so Table 3 trains at the config's widest range and Tables 2, 5 and 6 chain from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from pipeline.config import Config

__all__ = ["EXPERIMENTS", "Experiment", "Row", "equal_sample_overrides"]


@dataclass(frozen=True)
class Row:
    label: str  # the table's row label
    overrides: tuple[str, ...]  # --set assignments on top of the current config
    paper_row: str | None = None  # the paper's label of the row printed beside this one (paper_tables.yaml); None in
    # an experiment the paper has no table of
    rate: int | None = None  # the subsampling rate, for the paper's Table 6 rows


@dataclass(frozen=True)
class Experiment:
    name: str  # the command's NAME
    summary: str  # what it compares, in a few words (the command's help; the heading of a table the paper lacks)
    scope: Literal["widest", "every", "chain"]  # what is scored: the widest range trained alone, each range alone,
    # or the chain from the widest range after the last
    rows: tuple[Row, ...]
    comparisons: tuple[tuple[str, str], ...]  # (row, against row): the differences it calls (the paper's claims)
    table: int | None = None  # the paper's table number; None where the paper has no table of it
    stage: str = "evaluate"  # the stage every variant runs and is scored by
    metrics: str = "metrics.json"  # the file of that stage's output the figures are read from


ORIGINAL = ("precompute.interpolation=none", "scl.enabled=false")  # LCCNet's input, SCL off
MP = ("precompute.interpolation=maxpool", "scl.enabled=false")
MPSCL = ("precompute.interpolation=maxpool", "scl.enabled=true")
INTERPOLATIONS = (("original", "none", "original"), ("linear", "linear", "linear"),
                  ("avgpool", "avgpool", "average pooling"), ("maxpool", "maxpool", "max pooling"),
                  ("nearest", "nearest", "nearest neighbour"))  # (our label, precompute.interpolation, paper's row)
SUBSAMPLE_RATES = (1, 2, 4, 8)


def _subsample_rows() -> tuple[Row, ...]:
    return tuple(Row(f"{method}, rate {rate}", (f"precompute.subsample_rate={rate}", *overrides), method, rate)
                 for rate in SUBSAMPLE_RATES for method, overrides in (("LCCNet", ORIGINAL), ("MPSCL", MPSCL)))


EXPERIMENTS = {e.name: e for e in (
    Experiment("channels", "64 against 32 beams", "chain",
               (Row("64 (Ouster)", ("dataset.lidar=os1", *ORIGINAL), "64"),
                Row("32 (Velodyne)", ("dataset.lidar=vel", *ORIGINAL), "32")),
               (("32 (Velodyne)", "64 (Ouster)"),), table=2),
    Experiment("interpolation", "depth interpolation", "widest",
               tuple(Row(label, (f"precompute.interpolation={mode}", "scl.enabled=false"), paper)
                     for label, mode, paper in INTERPOLATIONS),
               tuple(("maxpool", label) for label, _, _ in INTERPOLATIONS if label != "maxpool"), table=3),
    Experiment("scl", "SCL per range", "every",
               (Row("original", ORIGINAL, "original"), Row("MP", MP, "MP"), Row("MPSCL", MPSCL, "MPSCL")),
               (("MP", "original"), ("MPSCL", "MP")), table=4),
    Experiment("chain", "the chain, MPSCL against LCCNet", "chain",
               (Row("LCCNet", ORIGINAL, "LCCNet"), Row("MPSCL", MPSCL, "MPSCL")),
               (("MPSCL", "LCCNet"),), table=5),
    Experiment("subsample", "subsampled point clouds", "chain", _subsample_rows(),
               tuple((f"MPSCL, rate {rate}", f"LCCNet, rate {rate}") for rate in SUBSAMPLE_RATES), table=6),
)}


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
