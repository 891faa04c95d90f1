"""The pipeline's stages, one module each.

Every stage module declares ``specs(config) -> list[StageSpec]``: what the stage reads from the config, what it
depends on, its code version, and a ``run`` of a few lines that calls the library. Stages hold no algorithm and no
command line: the science lives in ``pipeline/`` and the commands in :mod:`pipeline.cli`. :func:`build_specs` lists
them in dependency order.
"""

from __future__ import annotations

import importlib

from pipeline.config import Config
from pipeline.workflow.runner import StageSpec

STAGE_MODULES: tuple[str, ...] = ("synth", "ingest", "precompute", "train", "evaluate", "calibrate")  # dependency order


def build_specs(config: Config) -> list[StageSpec]:
    """All stage specs of ``config``, upstream before downstream."""
    return [spec for name in STAGE_MODULES for spec in importlib.import_module(f"stages.{name}").specs(config)]
