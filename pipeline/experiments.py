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

Deviation: the paper trains Table 3 only at 150/20; here its "widest range" follows the config (the tiny config's
widest is 50 cm / 5 deg), and every variant trains every range of the config (the chain and the SCL table need them).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["EXPERIMENTS", "Row", "rows_of"]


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
