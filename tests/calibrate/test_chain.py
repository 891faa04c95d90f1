"""The trained chain: which models it runs, where it starts, which model files it refuses."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.calibrate.chain import ModelChain
from pipeline.core.camera import PinholeCamera
from pipeline.core.depth import CameraTensor, network_depth
from pipeline.errors import InputError
from pipeline.learn.model_file import ModelFileError, load_model
from tests.calibrate.drives import CPU, chain_of


def test_the_offsets_pretraining_network_is_never_chained(models: Path, tmp_path: Path) -> None:
    """A train cache folder passed as --models also holds the model.pt of each train.pretrain phase (trained
    without rotation); the chain skips them."""
    folder = tmp_path / "train"
    shutil.copytree(models, folder)
    state = torch.load(folder / "20cm_2deg" / "model.pt", weights_only=True)
    (folder / "pretrain").mkdir()
    torch.save({**state, "stage": "pretrain_xz", "max_translation_m": 1.5, "max_rotation_deg": 0.0},
               folder / "pretrain" / "model.pt")
    assert [m.stage for m in chain_of(folder).models] == ["50cm_5deg", "20cm_2deg"]


def test_the_chain_can_start_at_a_narrower_range(models: Path) -> None:
    files = [load_model(p, CPU) for p in sorted(models.rglob("model.pt"))]
    assert [m.stage for m in ModelChain(files, 0.1, "20cm_2deg").models] == ["20cm_2deg"]
    assert [m.stage for m in ModelChain(files, 0.1, "50cm_5deg").models] == ["50cm_5deg", "20cm_2deg"]
    with pytest.raises(
        ModelFileError,
        match=r"^calibrate.start_stage: no model of the range 'wide' \(the models are of: "
        r"50cm_5deg, 20cm_2deg\)$",
    ):
        ModelChain(files, 0.1, "wide")


def test_a_model_file_without_validation_figures_is_refused(models, tmp_path):
    state = torch.load(next(models.rglob("model.pt")), weights_only=True)
    del state["validation"]
    torch.save(state, tmp_path / "old.pt")
    with pytest.raises(InputError, match=r"old\.pt: not a calibpipe model file of this version \(missing validation"):
        load_model(tmp_path / "old.pt", CPU)


@pytest.mark.parametrize("recorded,rendered", [("near", "near"), ("linear", "linear"), (None, "linear")])
def test_the_chain_renders_depth_with_the_encoding_of_its_model_files(models: Path, tmp_path: Path, recorded,
                                                                       rendered) -> None:
    """The depth the widest network is given is rendered with the encoding in the model files' input record; a file
    written before the record had one (None) was trained on linear depth."""
    for path in sorted(models.rglob("model.pt")):
        state = torch.load(path, weights_only=True)
        state["input"] = {k: v for k, v in state["input"].items() if k != "depth_encoding"}
        if recorded is not None:
            state["input"]["depth_encoding"] = recorded
        (tmp_path / path.parent.name).mkdir()
        torch.save(state, tmp_path / path.parent.name / "model.pt")
    chain = chain_of(tmp_path)
    assert chain.depth_encoding == rendered
    seen = []
    chain.widest.network.register_forward_pre_hook(lambda module, args: seen.append(args[1].clone()))
    camera = PinholeCamera.from_intrinsics(100.0, 100.0, 80.0, 48.0, None, 160, 96)
    rng = np.random.default_rng(7)
    z = rng.uniform(2.0, 60.0, 4000)
    cloud = np.stack([rng.uniform(-0.7, 0.7, 4000) * z, rng.uniform(-0.4, 0.4, 4000) * z, z], 1).astype(np.float32)
    chain.refine([np.zeros((96, 160, 3), np.uint8)], [cloud], camera, np.eye(4), batch_size=4)
    expected = network_depth(torch.from_numpy(cloud), None, CameraTensor.from_camera(camera), chain.input_size,
                             "maxpool", 80.0, rendered)
    other = network_depth(torch.from_numpy(cloud), None, CameraTensor.from_camera(camera), chain.input_size,
                          "maxpool", 80.0, "linear" if rendered == "near" else "near")
    assert len(seen) == 1 and torch.equal(seen[0], expected) and not torch.equal(seen[0], other)
