"""Shared pytest fixtures.

``realdata``: the folder of real RELLIS-3D and KITTI frames (``../shared/realdata`` beside the repository,
or ``$CALIBPIPE_REALDATA``). Tests that use it are skipped cleanly where it is absent, as it is for users
who clone the project.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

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
