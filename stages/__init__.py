"""The pipeline's stages, one module each.

Every stage module exposes ``specs(config) -> list[StageSpec]``: what the stage reads from the config, what it
depends on, and the ``run`` that turns its inputs into cached outputs. Stages stay thin; the science lives in
``pipeline/``. :func:`build_specs` lists them in dependency order.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from pipeline.config import Config
from pipeline.workflow.runner import StageSpec

STAGE_MODULES: tuple[str, ...] = ("synth", "ingest", "precompute", "train", "evaluate", "calibrate", "experiment")  # dependency order; each may also register a CLI command


def stage_modules() -> list[ModuleType]:
    return [importlib.import_module(f"stages.{name}") for name in STAGE_MODULES]


def build_specs(config: Config) -> list[StageSpec]:
    """All stage specs of ``config``, upstream before downstream."""
    return [spec for module in stage_modules() for spec in module.specs(config)]
