"""The MPSCL paper's own result figures (``paper_tables.yaml`` beside this module), looked up by experiment and row.

The file has an entry for each experiment whose ``table`` (:mod:`pipeline.workflow.experiments`, the one place the
paper's table numbers are kept) is a number, under the experiment's name: its caption, setup and rows.

Figures are in the paper's units: mean absolute error per axis in cm (x, y, z) and degrees (roll, pitch, yaw), and the
two averages ``mean_cm`` = (x + y + z) / 3 and ``mean_deg``. A figure the paper does not print is absent (``None``).
A single-stage row names its range as ``(translation cm, rotation deg)``; a Table 6 row its subsampling rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import yaml

from pipeline.learn.tables import COLUMNS
from pipeline.workflow.experiments import Experiment

__all__ = ["PaperRow", "PaperTable", "paper_of", "paper_table"]

PAPER_TABLES = Path(__file__).with_name("paper_tables.yaml")
_TABLE_KEYS = {"title", "setup", "rows"}
_ROW_KEYS = {"row", "range", "rate", *COLUMNS}


@dataclass(frozen=True)
class PaperRow:
    row: str  # the paper's label of the method or setting
    range: tuple[float, float] | None  # (translation cm, rotation deg) of a single-stage row, None for a chain
    rate: int | None  # the subsampling rate of a Table 6 row
    figures: dict[str, float]  # column -> the paper's figure; only the columns the paper prints


@dataclass(frozen=True)
class PaperTable:
    title: str  # the paper's caption, shortened
    setup: str  # what the paper trained and tested for it
    rows: tuple[PaperRow, ...]

    def find(self, row: str, range_: tuple[float, float] | None = None, rate: int | None = None) -> PaperRow | None:
        """The paper's row ``row`` (at the single-stage ``range_``, or the subsampling ``rate``), or ``None``."""
        for entry in self.rows:
            if entry.row == row and entry.range == range_ and entry.rate == rate:
                return entry
        return None


def _row(name: str, data: dict) -> PaperRow:
    unknown = set(data) - _ROW_KEYS
    if unknown or "row" not in data:
        raise ValueError(f"{PAPER_TABLES.name}: {name}: a row needs 'row' and takes only {sorted(_ROW_KEYS)}, "
                         f"got {sorted(data)}")
    span = data.get("range")
    return PaperRow(str(data["row"]), None if span is None else (float(span[0]), float(span[1])), data.get("rate"),
                    {column: float(data[column]) for column in COLUMNS if column in data})


def _table(name: str, data: dict) -> PaperTable:
    if set(data) != _TABLE_KEYS:
        raise ValueError(f"{PAPER_TABLES.name}: {name}: an entry takes exactly {sorted(_TABLE_KEYS)} (its number is "
                         f"the experiment's table), got {sorted(data)}")
    return PaperTable(str(data["title"]), str(data["setup"]), tuple(_row(name, row) for row in data["rows"]))


@cache
def _tables() -> dict[str, PaperTable]:
    return {name: _table(name, entry) for name, entry in yaml.safe_load(PAPER_TABLES.read_text()).items()}


def paper_table(name: str) -> PaperTable:
    """The paper's table for the experiment named ``name``, one whose ``table`` is a number (``KeyError``
    otherwise: :func:`paper_of` takes any experiment)."""
    return _tables()[name]


def paper_of(experiment: Experiment) -> PaperTable | None:
    """The paper's table of ``experiment``, ``None`` where the paper has none (its ``table`` is ``None``)."""
    return None if experiment.table is None else paper_table(experiment.name)
