"""The torch device of a ``device`` setting."""

from __future__ import annotations

import pytest
import torch

from pipeline.core.device import DeviceError, device_for
from pipeline.errors import InputError


def test_cpu_and_auto_without_cuda(monkeypatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert device_for("cpu", "train.device") == torch.device("cpu")
    assert device_for("auto", "train.device") == torch.device("cpu")


def test_auto_and_cuda_with_cuda(monkeypatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert device_for("auto", "calibrate.device") == torch.device("cuda")
    assert device_for("cuda", "calibrate.device") == torch.device("cuda")
    assert device_for("cpu", "calibrate.device") == torch.device("cpu")


def test_cuda_without_cuda_is_a_user_error_naming_the_setting(monkeypatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(DeviceError, match=r"^calibrate.device: cuda requested but no CUDA device is available$"):
        device_for("cuda", "calibrate.device")
    assert issubclass(DeviceError, InputError)  # one line, exit 1, as the errors it replaces
