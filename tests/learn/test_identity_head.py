"""The identity head (``model.head: identity``): an untrained network proposes almost no correction, its outputs
scale with the range it is trained for, and a saved model keeps that range."""

from __future__ import annotations

import math

import pytest
import torch

from pipeline.config import Config, ModelConfig, PrecomputeConfig, StageRange
from pipeline.learn.model.lccnet import LCCNet
from pipeline.learn.model_file import load_model, model_contents


def _config(head: str) -> Config:
    return Config(precompute=PrecomputeConfig(input_height=48, input_width=80),
                  model=ModelConfig(width_multiplier=0.125, feature_stride=16, head=head))


def _inputs() -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    return torch.rand(4, 3, 48, 80, generator=generator), torch.rand(4, 1, 48, 80, generator=generator)


def _angle_deg(q: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(2.0 * torch.acos(q[:, 3].abs().clamp(max=1.0)))


def test_an_untrained_identity_head_proposes_a_small_fraction_of_its_range() -> None:
    torch.manual_seed(0)
    network = LCCNet.from_config(_config("identity"), load_rgb_weights=False).set_output_range(0.5, 5.0).eval()
    with torch.no_grad():
        out = network(*_inputs())
    assert out["translation"].abs().max() < 0.02 * 0.5 and _angle_deg(out["quaternion_xyzw"]).max() < 0.02 * 5.0
    torch.manual_seed(0)
    lccnet = LCCNet.from_config(_config("lccnet"), load_rgb_weights=False).eval()
    with torch.no_grad():
        raw = lccnet(*_inputs())
    assert _angle_deg(raw["quaternion_xyzw"]).min() > 5.0  # LCCNet's head starts anywhere, beyond a 5 deg range


def test_the_identity_head_scales_with_the_range_and_a_saved_model_keeps_it(tmp_path) -> None:
    torch.manual_seed(1)
    config = _config("identity")
    network = LCCNet.from_config(config, load_rgb_weights=False).eval()
    rgb, depth = _inputs()
    with torch.no_grad():
        narrow = network.set_output_range(0.2, 2.0)(rgb, depth)
        wide = network.set_output_range(0.4, 2.0)(rgb, depth)
    torch.testing.assert_close(wide["translation"], 2.0 * narrow["translation"])
    assert network.rotation_half_sine.item() == pytest.approx(math.sin(math.radians(1.0)), rel=1e-6)  # float32
    stage = StageRange("40cm_4deg", 0.4, 4.0, 1)
    torch.save(model_contents(network.set_output_range(0.4, 4.0), stage, "k", config, {"error": {}, "baseline": {}}),
               tmp_path / "model.pt")
    loaded = load_model(tmp_path / "model.pt", torch.device("cpu")).network
    with torch.no_grad():
        again = loaded(rgb, depth)
        expected = network(rgb, depth)
    torch.testing.assert_close(again["translation"], expected["translation"])
    torch.testing.assert_close(again["quaternion_xyzw"], expected["quaternion_xyzw"])
    assert "max_translation_m" not in loaded.state_dict()  # the range is model.pt's, not a weight


def test_the_train_key_names_the_head_only_when_it_is_not_lccnets() -> None:
    from pipeline.config import config_from_dict
    from stages.train import specs

    default = specs(config_from_dict({}))[0].config["model"]
    assert "head" not in default  # the keys of models trained before the option existed stay valid
    assert specs(config_from_dict({"model": {"head": "lccnet"}}))[0].config["model"] == default
    identity = specs(config_from_dict({"model": {"head": "identity"}}))[0].config["model"]
    assert identity == {**default, "head": "identity"}
