"""model.pt's network-input record: the depth encoding a model was trained with, written and read back."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from pipeline.config import Config, ModelConfig, PrecomputeConfig, StageRange
from pipeline.learn.model.lccnet import LCCNet
from pipeline.learn.model_file import ModelFileError, load_model, model_contents

CPU = torch.device("cpu")
STAGE = StageRange("50cm_5deg", 0.5, 5.0, 1)


def _config(encoding: str) -> Config:
    return Config(precompute=PrecomputeConfig(input_height=48, input_width=80, depth_encoding=encoding),
                  model=ModelConfig(width_multiplier=0.125, feature_stride=16))


def _contents(encoding: str) -> dict:
    torch.manual_seed(0)
    config = _config(encoding)
    return model_contents(LCCNet.from_config(config, load_rgb_weights=False), STAGE, "k", config, {})


@pytest.mark.parametrize("encoding", ["linear", "near"])
def test_the_depth_encoding_is_recorded_and_read_back(tmp_path: Path, encoding: str) -> None:
    contents = _contents(encoding)
    assert contents["input"] == {"height": 48, "width": 80, "interpolation": "maxpool", "max_depth_m": 80.0,
                                 "depth_encoding": encoding}
    torch.save(contents, tmp_path / "model.pt")
    assert load_model(tmp_path / "model.pt", CPU).input["depth_encoding"] == encoding


def test_a_model_file_without_the_encoding_was_trained_on_linear_depth(tmp_path: Path) -> None:
    contents = _contents("linear")
    del contents["input"]["depth_encoding"]  # as the train stage wrote model.pt before the option existed
    torch.save(contents, tmp_path / "old.pt")
    assert load_model(tmp_path / "old.pt", CPU).input == {"height": 48, "width": 80, "interpolation": "maxpool",
                                                          "max_depth_m": 80.0, "depth_encoding": "linear"}


def test_an_unknown_encoding_in_a_model_file_is_refused(tmp_path: Path) -> None:
    contents = _contents("linear")
    contents["input"]["depth_encoding"] = "inverse"
    torch.save(contents, tmp_path / "odd.pt")
    with pytest.raises(ModelFileError, match=r"odd\.pt: unknown depth encoding 'inverse' \(expected one of linear, "
                                             r"near\)$"):
        load_model(tmp_path / "odd.pt", CPU)
