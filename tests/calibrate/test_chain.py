"""The trained chain: which models it runs, where it starts, which model files it refuses."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from pipeline.calibrate.chain import ModelChain
from pipeline.errors import InputError
from pipeline.learn.model_file import ModelFileError, load_model
from tests.calibrate.drives import CPU, chain_of


def test_the_offsets_pretraining_network_is_never_chained(models: Path, tmp_path: Path) -> None:
    """A train cache folder passed as --models also holds the model.pt of each train.pretrain phase (trained
    without rotation); the chain skips them."""
    folder = tmp_path / "train"
    shutil.copytree(models, folder)
    state = torch.load(folder / "20cm_2deg" / "model.pt", weights_only=False)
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
    state = torch.load(next(models.rglob("model.pt")), weights_only=False)
    del state["validation"]
    torch.save(state, tmp_path / "old.pt")
    with pytest.raises(InputError, match=r"old\.pt: not a calibpipe model file of this version \(missing validation"):
        load_model(tmp_path / "old.pt", CPU)
