"""Configuration: the shipped YAML files, strict validation with key paths, --set overrides, field help."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from pipeline.config import Config, config_from_dict, dump_yaml, load_config, parse_yaml
from pipeline.errors import ConfigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_default_yaml_is_the_built_in_default() -> None:
    assert load_config(CONFIGS / "default.yaml") == Config()


def test_paper_setup_is_the_default() -> None:
    config = Config()
    assert [(s.max_translation_m, s.max_rotation_deg) for s in config.stages] == [
        (1.5, 20.0), (1.0, 10.0), (0.5, 5.0), (0.2, 2.0), (0.1, 1.0)
    ]
    assert config.precompute.interpolation == "maxpool"
    assert config.scl.enabled and config.dataset.lidar == "vel"
    assert (config.train.lr, config.train.weight_decay, config.train.batch_size) == (3e-4, 5e-6, 120)


PIPELINE_CONFIGS = sorted(p.name for p in CONFIGS.glob("*.yaml"))


@pytest.mark.parametrize("name", PIPELINE_CONFIGS)
def test_every_shipped_config_loads(name: str) -> None:
    assert isinstance(load_config(CONFIGS / name), Config)


def test_dump_then_load_round_trips(tmp_path: Path) -> None:
    config = load_config(CONFIGS / "tiny.yaml", ["train.lr=1e-4"])
    path = tmp_path / "resolved.yaml"
    path.write_text(dump_yaml(config))
    assert load_config(path) == config


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"train": {"lr": "fast"}}, 'train.lr: expected a positive float, got "fast"'),
        ({"train": {"lr": -1}}, "train.lr: expected a positive float, got -1"),
        ({"train": {"lrr": 1}}, "train.lrr: unknown key (expected one of: batch_size,"),
        ({"bogus": {}}, "bogus: unknown key (expected one of: synth, dataset,"),
        ({"synth": {"frames": 0}}, "synth.frames: expected an integer with 1 <= value <= 10000000, got 0"),
        ({"synth": {"frames": 2.5}}, "synth.frames: expected an integer with 1 <= value <= 10000000, got 2.5"),
        ({"scl": {"enabled": "yes please"}}, 'scl.enabled: expected true or false, got "yes please"'),
        ({"precompute": {"interpolation": "cubic"}}, 'precompute.interpolation: expected one of "none", "maxpool"'),
        ({"dataset": {"distortion": [1, 2]}}, "dataset.distortion: expected a list of 5 numbers, got [1, 2]"),
        (
            {"stages": [{"name": "x", "max_rotation_deg": 0}]},
            "stages.0.max_rotation_deg: expected a positive float, got 0",
        ),
        ({"train": 3}, "train: expected a mapping, got 3"),
        ({"train": {"dropout": 0.1}}, "train.dropout: unknown key"),
        ({"model": {"dropout": 1.5}}, "model.dropout: expected a float with 0 <= value <= 1, got 1.5"),
        (
            {"train": {"pretrain": [{"translation_axes": ["x", "x"]}]}},
            'train.pretrain.0.translation_axes: expected a non-empty list, no item twice, each one of "x", "y", "z", '
            'got ["x", "x"]',
        ),
        (
            {"stages": [{"name": "s", "translation_axes": []}]},
            "stages.0.translation_axes: expected a non-empty list, no item twice",
        ),
        (
            {"train": {"pretrain": [{"epochs": 0}]}},
            "train.pretrain.0.epochs: expected an integer with 1 <= value <= 10000000, got 0",
        ),
        (
            {"stages": [{"name": "s", "lr_gamma": 0}]},
            "stages.0.lr_gamma: expected a float with 0 < value <= 1 or null, got 0",
        ),
        (
            {"stages": [{"name": "s", "translation_axes": ["w"]}]},
            'stages.0.translation_axes.0: expected one of "x", "y", "z", got "w"',
        ),
    ],
)
def test_invalid_values_name_the_key_and_what_was_expected(data: dict, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        config_from_dict(data)
    assert str(info.value).startswith(message)
    assert "\n" not in str(info.value)


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("train:\n  lr: fast\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: train\.lr: expected a positive float"):
        load_config(bad)
    bad.write_text("train: [unclosed\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: not valid YAML at line 2"):
        load_config(bad)
    bad.write_text("- a list\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: expected a mapping of config sections, got list"):
        load_config(bad)
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot read config file"):
        load_config(tmp_path / "missing.yaml")


def test_depth_encoding_is_linear_by_default_and_checked(tmp_path: Path) -> None:
    assert Config().precompute.depth_encoding == "linear"  # LCCNet's z / max_depth_m
    assert load_config(None, ["precompute.depth_encoding=near"]).precompute.depth_encoding == "near"
    bad = tmp_path / "bad.yaml"
    bad.write_text("precompute:\n  depth_encoding: inverse\n")
    with pytest.raises(ConfigError, match=r'^[^\n]*bad\.yaml: precompute\.depth_encoding: expected one of "linear", '
                                          r'"near", got "inverse"$'):
        load_config(bad)


def test_yaml_scalars_keep_sequence_names_and_read_exponents() -> None:
    assert parse_yaml("a: 00001\nb: 3e-4\nc: 12\nd: [00000, 00004]") == {
        "a": "00001",
        "b": 3e-4,
        "c": 12,
        "d": ["00000", "00004"],
    }
    assert load_config(None, ["dataset.sequences=[00000,00003]"]).dataset.sequences == ("00000", "00003")


def test_set_overrides_fields_lists_and_validates() -> None:
    config = load_config(CONFIGS / "tiny.yaml", ["train.lr=1e-4", "stages.1.epochs=7", "dataset.root=/data/rellis"])
    assert config.train.lr == 1e-4 and config.stages[1].epochs == 7 and config.dataset.root == "/data/rellis"
    assert config.stages[0] == load_config(CONFIGS / "tiny.yaml").stages[0]
    assert load_config(None, ["model.rgb_weights=null"]).model.rgb_weights is None
    with pytest.raises(ConfigError, match=r"--set train\.lrr: unknown key train\.lrr"):
        load_config(None, ["train.lrr=1"])
    with pytest.raises(ConfigError, match=r"--set stages\.9\.epochs: index 9 out of range \(the list has 5 items\)"):
        load_config(None, ["stages.9.epochs=1"])
    with pytest.raises(ConfigError, match=r"--set train\.lr: expected key\.path=value"):
        load_config(None, ["train.lr"])
    with pytest.raises(ConfigError, match='train.lr: expected a positive float, got "fast"'):
        load_config(None, ["train.lr=fast"])


def test_set_reaches_items_of_a_list_whose_default_is_empty() -> None:
    # train.pretrain defaults to no phase; its items still have a schema for --set
    config = load_config(CONFIGS / "cpu-offsets.yaml", ["train.pretrain.1.epochs=9"])
    assert config.train.pretrain[1].epochs == 9 and config.train.pretrain[1].name == "pretrain_xyz"
    assert config.train.pretrain[0] == load_config(CONFIGS / "cpu-offsets.yaml").train.pretrain[0]
    with pytest.raises(ConfigError, match=r"unknown key train\.pretrain\.0\.epoch \(expected one of: name, "
                                          r"max_translation_m, epochs, translation_axes\)"):
        load_config(CONFIGS / "cpu-offsets.yaml", ["train.pretrain.0.epoch=1"])


def test_set_reaches_items_of_an_optional_list_the_config_gives() -> None:
    # a range's lr_milestones defaults to null (use train's); cpu-offsets gives 50cm_5deg its own [20, 30]
    config = load_config(CONFIGS / "cpu-offsets.yaml", ["stages.1.lr_milestones.0=5"])
    assert config.stages[1].lr_milestones == (5, 30)
    with pytest.raises(ConfigError, match=r"--set stages\.1\.lr_milestones\.0: stages\.1\.lr_milestones is null here, "
                                          r"with no items or sub-keys; set it whole "
                                          r"\(--set 'stages\.1\.lr_milestones=VALUE'\)"):
        load_config(CONFIGS / "tiny.yaml", ["stages.1.lr_milestones.0=5"])
    assert load_config(CONFIGS / "tiny.yaml", ["stages.1.lr_milestones=[5]"]).stages[1].lr_milestones == (5,)


def test_every_field_has_one_line_of_help() -> None:
    import dataclasses

    from pipeline.config import schema

    sections = [getattr(schema, name) for name in dir(schema) if name.endswith("Config") or name in ("StageRange",
                                                                                                   "PretrainPhase")]
    missing = [f"{cls.__name__}.{f.name}" for cls in sections if dataclasses.is_dataclass(cls)
               for f in dataclasses.fields(cls) if not f.metadata.get("help")]
    assert len(sections) == 15 and missing == []


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("train.batch_size=100000000000000000000000000000000",
         "train.batch_size: expected an integer with 1 <= value <= 65536, got 100000000000000000000000000000000"),
        ("train.batch_size=65537", "train.batch_size: expected an integer with 1 <= value <= 65536, got 65537"),
        ("precompute.input_height=100000000",
         "precompute.input_height: expected an integer with 1 <= value <= 8192, got 100000000"),
        ("precompute.input_width=8193", "precompute.input_width: expected an integer with 1 <= value <= 8192"),
        ("synth.width=10000", "synth.width: expected an integer with 1 <= value <= 8192"),
        ("synth.frames=10000001", "synth.frames: expected an integer with 1 <= value <= 10000000"),
        ("synth.drives=10000001", "synth.drives: expected an integer with 0 <= value <= 10000000"),
        ("stages.0.epochs=10000001", "stages.0.epochs: expected an integer with 1 <= value <= 10000000"),
        ("train.seed=4294967296", "train.seed: expected an integer with 0 <= value <= 4294967295"),
        ("train.lr_milestones=[5, 100000000]",
         "train.lr_milestones.1: expected an integer with 0 <= value <= 10000000, got 100000000"),
        ("train.lr_milestones=[-1]", "train.lr_milestones.0: expected an integer with 0 <= value <= 10000000"),
        ("stages.0.lr_milestones=[-1]",
         "stages.0.lr_milestones.0: expected an integer with 0 <= value <= 10000000, got -1"),
        ("train.lr_milestones=3", "train.lr_milestones: expected a list, each item an integer with 0 <= value"),
        ("evaluate.batch_size=1000000", "evaluate.batch_size: expected an integer with 1 <= value <= 65536"),
        ("calibrate.max_frames=1e9", "calibrate.max_frames: expected an integer with 1 <= value <= 10000000"),
        ("train.scl_batch_size=41", "train.scl_batch_size: expected an integer with 1 <= value <= 40"),
    ],
)
def test_integers_have_upper_bounds(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    assert str(info.value).startswith(message)


def test_every_integer_field_is_bounded_above() -> None:
    import dataclasses
    import typing

    from pipeline.config import schema

    unbounded = []
    for cls in (v for v in vars(schema).values() if dataclasses.is_dataclass(v) and isinstance(v, type)):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            ints = {hints[f.name], *typing.get_args(hints[f.name])} & {int, tuple[int, ...]}
            check = f.metadata.get("check")
            if ints and not (isinstance(check, schema.Range) and check.high is not None):
                unbounded.append(f"{cls.__name__}.{f.name}")
    assert unbounded == []


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("train: {lr: .nan}", "train.lr: expected a positive float, got NaN"),
        ("train: {lr: .inf}", "train.lr: expected a positive float, got Infinity"),
        ("train: {lr: -.inf}", "train.lr: expected a positive float, got -Infinity"),
        ("train: {lr: 1e400}", "train.lr: expected a positive float, got Infinity"),
        ("train: {lr: nan}", 'train.lr: expected a positive float, got "nan"'),
        ("model: {dropout: .nan}", "model.dropout: expected a float with 0 <= value <= 1, got NaN"),
        ("train: {batch_size: .inf}", "train.batch_size: expected an integer with 1 <= value <= 65536, got Infinity"),
        ("train: {batch_size: -16}", "train.batch_size: expected an integer with 1 <= value <= 65536, got -16"),
        ("precompute: {input_height: -256}",
         "precompute.input_height: expected an integer with 1 <= value <= 8192, got -256"),
        ("synth: {width: 0}", "synth.width: expected an integer with 1 <= value <= 8192, got 0"),
        ("precompute: {max_depth_m: -80.0}", "precompute.max_depth_m: expected a positive float, got -80.0"),
    ],
)
def test_non_finite_and_negative_values_are_refused(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value) == f"{path}: {message}"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("stages.0=null", "--set stages.0: expected a mapping (one item's fields), got null"),
        ("train.pretrain=[null]", "train.pretrain.0: expected a mapping, got null"),
        ("stages=[{name: a}, null]", "stages.1: expected a mapping, got null"),
        ("train=null", "--set train: expected a mapping (the section's fields), got null"),
        ("calibrate.refine=null", "--set calibrate.refine: expected a mapping (the section's fields), got null"),
    ],
)
def test_null_where_a_mapping_must_be_is_refused(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    assert str(info.value) == message


def test_a_null_item_in_a_file_is_refused_and_an_empty_section_kept(tmp_path: Path) -> None:
    path = tmp_path / "nulls.yaml"
    path.write_text("stages:\n  - {name: a}\n  -\n")
    with pytest.raises(ConfigError, match=r"nulls\.yaml: stages\.1: expected a mapping, got null$"):
        load_config(path)
    path.write_text("calibrate:\n  refine:\n    # enabled: false\ntrain:\n")
    assert load_config(path) == Config()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('dataset: {root: !!binary aGVsbG8=}', 'dataset.root: expected a string or null, got b\'hello\''),
        ('train: {lr: !!binary aGVsbG8=}', "train.lr: expected a positive float, got b'hello'"),
        ("dataset: {sequences: [!!binary aGVsbG8=]}", "dataset.sequences.0: expected a string, got b'hello'"),
        ("dataset: {root: !!set {a, b}}", "dataset.root: expected a string or null, got {"),
    ],
)
def test_binary_and_set_values_are_not_strings(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "odd.yaml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: {message}")


def test_fields_added_after_caches_existed_join_the_key_only_away_from_their_default():
    from pipeline.config import (
        DatasetConfig,
        ModelConfig,
        PrecomputeConfig,
        RefineConfig,
        SclConfig,
        StageRange,
        SynthConfig,
        TrainConfig,
        keyed_plain,
    )

    marked = {(cls.__name__, f.name) for cls in (SynthConfig, DatasetConfig, PrecomputeConfig, ModelConfig, TrainConfig,
                                                  SclConfig, StageRange, RefineConfig)
              for f in dataclasses.fields(cls) if f.metadata.get("unkeyed_at_default")}
    assert ("TrainConfig", "optimizer") in marked and ("RefineConfig", "objective") in marked
    default = config_from_dict({})
    assert "optimizer" not in keyed_plain(default.train) and keyed_plain(default.train)["lr"] == default.train.lr
    assert keyed_plain(config_from_dict({"train": {"optimizer": "adamw"}}).train)["optimizer"] == "adamw"
    nested = keyed_plain(default.calibrate)  # at any depth: calibrate.refine.objective
    assert "objective" not in nested["refine"] and "enabled" in nested["refine"]
    ranges = keyed_plain(config_from_dict({"stages": [{"name": "a"}, {"name": "b", "scl_weight": 0.5}]}).stages)
    assert "scl_weight" not in ranges[0] and ranges[1]["scl_weight"] == 0.5  # lists of sections too


def test_the_command_line_choices_are_the_schemas_literals():
    from click.testing import CliRunner

    from pipeline.cli import cli
    from pipeline.config import CalibrateConfig, SynthConfig, field_choices

    assert field_choices(CalibrateConfig, "backend") == ("loky", "threading", "dask", "ray")
    assert field_choices(SynthConfig, "lidar") == ("os1", "vel", "both")
    with pytest.raises(TypeError, match="CalibrateConfig.jobs is not a Literal field"):
        field_choices(CalibrateConfig, "jobs")
    calibrate_help = CliRunner().invoke(cli, ["calibrate", "--help"]).output
    synth_help = CliRunner().invoke(cli, ["synth", "--help"]).output
    assert "[loky|threading|dask|ray]" in calibrate_help and "[os1|vel|both]" in synth_help
