"""Shared pytest fixtures.

``realdata``: the folder of real RELLIS-3D and KITTI frames (``../shared/realdata`` beside the repository,
or ``$CALIBPIPE_REALDATA``). Tests that use it are skipped cleanly where it is absent, as it is for users
who clone the project.

``drive`` and ``models`` (module-scoped): a synthetic ROS 2 drive with its truth, and a folder of two untrained,
seeded models saved as the train stage saves them (tests/calibrate/drives.py); the calibrate tests and the
``calibrate`` command's tests use them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.config import Config, ModelConfig, PrecomputeConfig, StageRange
from pipeline.learn.model.lccnet import LCCNet
from pipeline.learn.model_file import model_contents
from pipeline.synth.drive import write_drive
from tests.calibrate.drives import LEARNED, SYNTH

REPO_ROOT = Path(__file__).resolve().parents[1]


def _realdata_dir() -> Path:
    env = os.environ.get("CALIBPIPE_REALDATA")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "realdata"


@pytest.fixture(scope="session")
def realdata() -> Path:
    path = _realdata_dir()
    if not path.is_dir():
        pytest.skip(f"real sample data not found at {path} (set CALIBPIPE_REALDATA)")
    return path


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("drives")
    truth = write_drive(out, 0, SYNTH, jobs=1)
    return out / "drive_00.mcap", truth


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("models")
    config = Config(precompute=PrecomputeConfig(input_height=48, input_width=80),
                    model=ModelConfig(width_multiplier=0.125, feature_stride=16))
    for i, stage in enumerate([StageRange("50cm_5deg", 0.5, 5.0, 1), StageRange("20cm_2deg", 0.2, 2.0, 1)]):
        torch.manual_seed(i)
        network = LCCNet.from_config(config, load_rgb_weights=False)
        (folder / stage.name).mkdir()
        torch.save(model_contents(network, stage, f"key{i}", config, LEARNED), folder / stage.name / "model.pt")
    return folder
