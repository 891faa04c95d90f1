"""The config a stage's ``run`` receives: only the sections its cache key holds.

A stage's key holds the config it reads (:class:`~pipeline.workflow.runner.StageSpec` ``config``); a value it reads
outside its key would not recompute it when changed. So a run gets a :class:`~pipeline.config.Config` whose sections
are the real ones where the key of the stage, or of a stage upstream of it, names that section at its top level
(``{"train": ..., "evaluate": {"batch_size": ...}}`` names ``train`` and ``evaluate``) or where a spec declares a
section it reads in ``reads`` because its key holds what it reads there in derived form (precompute's ``stages``
entry is made from ``train.pretrain``), and a guard everywhere else
that refuses to be read (:class:`UndeclaredConfigRead`, a bug of the stage, not of the user's config). The check is
per section: a key that holds part of a section (``evaluate.batch_size``) lets the run read all of it, so the key must
name the fields that change what is written (``tests/workflow/test_stage_config.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from pipeline.config import Config

__all__ = ["UndeclaredConfigRead", "declared_sections", "stage_config"]

SECTIONS = tuple(f.name for f in dataclasses.fields(Config))


class UndeclaredConfigRead(RuntimeError):
    """A stage read a config section its cache key does not hold."""


class _Undeclared:
    """Stands in for a section a stage did not declare: reading any field of it raises."""

    def __init__(self, stage: str, section: str) -> None:
        self._where = (stage, section)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):  # copy, pickle and the like probe for optional protocols
            raise AttributeError(name)
        stage, section = self._where
        raise UndeclaredConfigRead(f"{stage} read config.{section}.{name}, but its cache key holds no {section} "
                                   "section: a change there would not recompute it (add what it reads to its key)")


def declared_sections(key_materials: Iterable[Mapping[str, Any]]) -> set[str]:
    """The config sections named at the top level of the given key materials (a stage's and its upstreams')."""
    return {name for material in key_materials for name in material if name in SECTIONS}


def stage_config(config: Config, stage: str, sections: set[str]) -> Config:
    """``config`` with each section outside ``sections`` replaced by a guard that raises when read."""
    return dataclasses.replace(config, **{name: _Undeclared(stage, name) for name in SECTIONS
                                          if name not in sections})
