"""The pipeline's stages, one module each.

Every stage module exposes ``specs(config) -> list[StageSpec]``: what the stage reads from the config, what it
depends on, and the ``run`` that turns its inputs into cached outputs. Stages stay thin; the science lives in
``pipeline/``. :func:`build_specs` lists them in dependency order.
"""

from __future__ import annotations

from pipeline.config import Config
from pipeline.runner import StageSpec

STAGE_MODULES: tuple[str, ...] = ()


def build_specs(config: Config) -> list[StageSpec]:
    """All stage specs of ``config``, upstream before downstream."""
    import importlib

    specs: list[StageSpec] = []
    for module_name in STAGE_MODULES:
        specs.extend(importlib.import_module(f"stages.{module_name}").specs(config))
    return specs
