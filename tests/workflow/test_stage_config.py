"""A stage's run gets only the config sections its cache key (or an upstream key) names: reading another is an
error, so that no stage silently depends on a value that would not recompute it."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import pytest

from pipeline.config import config_from_dict
from pipeline.workflow.runner import Pipeline, StageRun, StageSpec
from pipeline.workflow.stage_config import UndeclaredConfigRead, declared_sections, stage_config
from stages import build_specs


def test_only_the_sections_a_key_names_are_declared():
    assert declared_sections([{"train": {}, "stage": {}}, {"precompute": {}, "stages": []}]) == {
        "train", "precompute", "stages"}  # "stage" is no section of the config


def test_an_undeclared_section_refuses_to_be_read_and_still_copies():
    config = stage_config(config_from_dict({}), "train.a", {"train"})
    assert config.train.lr > 0
    with pytest.raises(UndeclaredConfigRead, match=r"^train.a read config.evaluate.batch_size, but its cache key holds "
                                                    r"no evaluate section"):
        _ = config.evaluate.batch_size
    assert copy.deepcopy(config).train == config.train and pickle.loads(pickle.dumps(config)).train == config.train


def _reading(section: str, field: str, seen: list):
    def run(stage: StageRun) -> dict:
        seen.append(getattr(getattr(stage.config, section), field))
        return {}
    return run


def test_a_run_reads_its_own_and_its_upstreams_sections_and_nothing_else(tmp_path: Path):
    config = config_from_dict({"train": {"lr": 0.5}, "evaluate": {"batch_size": 3}})
    seen: list = []
    up = StageSpec(name="up", folder="up", version=1, config={"train": {"lr": 0.5}}, run=lambda stage: {})
    down = StageSpec(name="down", folder="down", version=1, config={"x": 1}, upstream=("up",),
                     run=_reading("train", "lr", seen))
    Pipeline(config, tmp_path, [up, down]).run(["down"])
    assert seen == [0.5]  # the upstream's section
    sneaky = StageSpec(name="sneaky", folder="sneaky", version=1, config={"train": {}},
                       run=_reading("evaluate", "batch_size", seen))
    with pytest.raises(UndeclaredConfigRead, match="sneaky read config.evaluate.batch_size"):
        Pipeline(config, tmp_path, [sneaky]).run(["sneaky"])


def test_training_keys_the_validation_batch_size_it_reads():
    train = [s for s in build_specs(config_from_dict({"evaluate": {"batch_size": 7}})) if s.name.startswith("train.")]
    assert train and all(s.config["evaluate"] == {"batch_size": 7} for s in train)
