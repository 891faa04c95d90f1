"""calibpipe's configuration: the typed tree (:mod:`pipeline.config.schema`), config files with presets, bases and
``--set`` overrides (:mod:`pipeline.config.files`), and the field-by-field help of ``config show --doc``
(:mod:`pipeline.config.doc`). The names below are the package's public API."""

from pipeline.config.doc import render_doc
from pipeline.config.files import (
    ConfigSources,
    dump_yaml,
    find_config,
    load_config,
    parse_yaml,
    preset_names,
    resolve_config,
)
from pipeline.config.schema import (
    CalibrateConfig,
    Config,
    DatasetConfig,
    EvaluateConfig,
    FleetConfig,
    IngestConfig,
    ModelConfig,
    PrecomputeConfig,
    PretrainPhase,
    RefineConfig,
    SclConfig,
    StageRange,
    SynthConfig,
    TrainConfig,
    ViewsConfig,
    config_from_dict,
    field_choices,
    keyed_plain,
    pretraining_ranges,
    to_plain,
    trained_ranges,
)

__all__ = [
    "CalibrateConfig", "Config", "ConfigSources", "DatasetConfig", "EvaluateConfig", "FleetConfig", "IngestConfig",
    "ModelConfig",
    "PrecomputeConfig", "PretrainPhase", "RefineConfig", "SclConfig", "StageRange", "SynthConfig", "TrainConfig",
    "ViewsConfig",
    "config_from_dict", "dump_yaml", "field_choices", "find_config", "keyed_plain", "load_config", "parse_yaml",
    "preset_names", "pretraining_ranges", "render_doc",
    "resolve_config", "to_plain", "trained_ranges",
]
