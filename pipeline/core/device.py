"""Where the networks run: the ``device`` settings (``train.device``, ``calibrate.device``) as a torch device.

``auto`` is CUDA when one is available and the CPU otherwise; ``cuda`` without a CUDA device is a user error naming
the setting; ``cpu`` is the CPU.
"""

from __future__ import annotations

import torch

from pipeline.errors import InputError


class DeviceError(InputError):
    """A device was asked for that this machine does not have."""


def device_for(wanted: str, setting: str) -> torch.device:
    """The torch device of a ``device`` setting (``auto``, ``cuda`` or ``cpu``) named ``setting`` in errors."""
    if wanted == "cuda" and not torch.cuda.is_available():
        raise DeviceError(f"{setting}: cuda requested but no CUDA device is available")
    return torch.device("cuda" if wanted in ("cuda", "auto") and torch.cuda.is_available() else "cpu")
