"""ResNet-18 encoders for LCCNet, written from scratch, and a strict loader for local torchvision weights.

Topology (He et al.; as torchvision's ``resnet18``): stem ``conv 7x7 / 2`` -> ``maxpool 3 / 2 / 1`` -> four stages
of two ``BasicBlock`` each (``conv3x3 - BN - ReLU - conv3x3 - BN`` + shortcut, ReLU), 64 / 128 / 256 / 512
channels, strides 1 / 2 / 2 / 2 (output strides 4 / 8 / 16 / 32). The first block of a stage whose stride or
width changes gets the ``downsample`` shortcut ``conv1x1 / s - BN``. There is no ``avgpool`` and no ``fc``: LCCNet
uses the feature map. Sub-module names follow torchvision, so at width 1.0 the ``state_dict`` of
:class:`ResNetEncoder` has torchvision's keys and shapes minus ``fc.weight`` / ``fc.bias`` (``conv1.weight``,
``bn1.*``, ``layer1.0.conv1.weight``, ..., ``layer2.0.downsample.0.weight``, ``layer2.0.downsample.1.*``, ...).

- :class:`ResNetEncoder` -- the RGB encoder (3-channel input, stem ``conv(bias=False) - BN - ReLU``).
- :class:`LidarResNetEncoder` -- LCCNet's depth encoder: the same stages behind a 1-channel stem
  ``conv 7x7 / 2 (bias=True)`` **without BatchNorm**, LeakyReLU(0.1), the same maxpool.
- ``num_stages`` = 4 (stride 32, LCCNet's ``layer4`` features), 3 (stride 16: ``layer4`` is not built at all) or 2
  (stride 8: ``layer2``'s features, neither ``layer3`` nor ``layer4`` built).
- Width: every channel count is :func:`scaled_channels` ``(base, width_multiplier)`` (a multiple of 8, at least 8);
  1.0 reproduces ResNet-18 exactly.

Initialisation: every convolution Kaiming-normal (``fan_in``, ReLU gain; bias 0), BatchNorm weight 1 / bias 0 --
LCCNet's rule (its constructor re-initialises all convolutions that way). torchvision itself uses ``fan_out``.

:func:`load_torchvision_weights` loads a local torchvision ``resnet18`` ImageNet state dict into a
:class:`ResNetEncoder` after that initialisation and nothing re-initialises it afterwards. **Deviation from
LCCNet**: LCCNet's ``ResnetEncoder(pretrained=True)`` loads the ImageNet weights and then its constructor's
Kaiming loop overwrites every convolution (only the BN statistics stay pretrained), so LCCNet's "pretrained" RGB
encoder is effectively random; calibpipe keeps the loaded weights, as the papers describe. The expected input of
those weights is an RGB image in [0, 1] normalised once with the ImageNet mean/std (done inside
:class:`~pipeline.learn.model.lccnet.LCCNet`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from pipeline.errors import InputError

__all__ = [
    "BasicBlock",
    "LidarResNetEncoder",
    "ResNetEncoder",
    "STAGE_CHANNELS",
    "WeightsError",
    "init_conv_weights",
    "load_torchvision_weights",
    "scaled_channels",
]

STAGE_CHANNELS = (64, 128, 256, 512)  # ResNet-18 stage widths at width 1.0
BLOCKS_PER_STAGE = (2, 2, 2, 2)  # ResNet-18


class WeightsError(InputError, ValueError):
    """A weights file cannot be loaded into an encoder: missing/unreadable file, missing or mismatched key, wrong
    width. The message names the file and the first offending key. (Also a :class:`~pipeline.errors.InputError`,
    so the CLI reports it as a one-line user error.)"""


def scaled_channels(base: int, width_multiplier: float) -> int:
    """``base * width_multiplier`` rounded to the nearest multiple of 8 (halves up), at least 8."""
    if not (width_multiplier > 0 and math.isfinite(width_multiplier)):
        raise ValueError(f"width_multiplier must be a positive number, got {width_multiplier!r}")
    return max(8, int(math.floor(base * width_multiplier / 8.0 + 0.5)) * 8)


def init_conv_weights(module: nn.Module) -> None:
    """Kaiming-normal (``fan_in``, ReLU gain) for every Conv2d in ``module``, zero conv biases; BN weight 1, bias 0."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


class BasicBlock(nn.Module):
    """``relu(bn2(conv2(relu(bn1(conv1(x))))) + shortcut(x))``; ``conv1`` carries the stride."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_channels != out_channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + shortcut)


class _ResNetTrunk(nn.Module):
    """Shared part of both encoders: the stages ``layer1..layer{num_stages}`` after a stem built by the subclass."""

    def __init__(self, in_channels: int, width_multiplier: float, num_stages: int) -> None:
        super().__init__()
        if num_stages not in (2, 3, 4):
            raise ValueError(f"num_stages must be 2 (stride 8), 3 (stride 16) or 4 (stride 32), got {num_stages}")
        self.in_channels = int(in_channels)
        self.width_multiplier = float(width_multiplier)
        self.num_stages = int(num_stages)
        self.stage_channels = tuple(scaled_channels(c, width_multiplier) for c in STAGE_CHANNELS[:num_stages])
        self.stem_channels = self.stage_channels[0]
        self.out_channels = self.stage_channels[-1]
        self.stride = 2 ** (num_stages + 1)

    def _build_stages(self) -> None:
        channels = self.stem_channels
        for index, (out, blocks) in enumerate(zip(self.stage_channels, BLOCKS_PER_STAGE)):
            stride = 1 if index == 0 else 2
            layers = [BasicBlock(channels, out, stride)] + [BasicBlock(out, out, 1) for _ in range(blocks - 1)]
            self.add_module(f"layer{index + 1}", nn.Sequential(*layers))
            channels = out

    def stem(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, in_channels, H, W)`` -> ``(B, out_channels, ceil(H / stride), ceil(W / stride))``."""
        if x.dim() != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"{type(self).__name__} expects (B, {self.in_channels}, H, W) input, got {tuple(x.shape)}"
            )
        x = self.stem(x)
        for index in range(self.num_stages):
            x = getattr(self, f"layer{index + 1}")(x)
        return x


class ResNetEncoder(_ResNetTrunk):
    """torchvision-compatible ResNet-18 trunk (RGB): ``conv1 - bn1 - relu - maxpool - layer1..layerN``."""

    def __init__(self, in_channels: int = 3, width_multiplier: float = 1.0, num_stages: int = 4) -> None:
        super().__init__(in_channels, width_multiplier, num_stages)
        self.conv1 = nn.Conv2d(in_channels, self.stem_channels, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(self.stem_channels)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self._build_stages()
        init_conv_weights(self)

    def stem(self, x: torch.Tensor) -> torch.Tensor:
        return self.maxpool(self.relu(self.bn1(self.conv1(x))))


class LidarResNetEncoder(_ResNetTrunk):
    """LCCNet's depth encoder: ``conv1 (bias, no BN) - LeakyReLU(0.1) - maxpool - layer1..layerN``."""

    def __init__(self, in_channels: int = 1, width_multiplier: float = 1.0, num_stages: int = 4) -> None:
        super().__init__(in_channels, width_multiplier, num_stages)
        self.conv1 = nn.Conv2d(in_channels, self.stem_channels, 7, stride=2, padding=3, bias=True)
        self.act = nn.LeakyReLU(0.1, inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self._build_stages()
        init_conv_weights(self)

    def stem(self, x: torch.Tensor) -> torch.Tensor:
        return self.maxpool(self.act(self.conv1(x)))


# --------------------------------------------------------------------------------------------------
# Loading torchvision weights


def _ignorable(key: str, encoder: ResNetEncoder) -> bool:
    """File keys a torchvision resnet18 has that the encoder deliberately lacks: ``fc.*`` and unbuilt stages."""
    if key.startswith("fc."):
        return True
    return any(key.startswith(f"layer{s}.") for s in range(encoder.num_stages + 1, len(STAGE_CHANNELS) + 1))


def load_torchvision_weights(encoder: ResNetEncoder, path: str | Path) -> tuple[str, ...]:
    """Load a local torchvision ``resnet18`` state dict (``.pth``) into ``encoder``; returns the ignored file keys.

    Strict: every key of ``encoder.state_dict()`` must be in the file with the same shape, except the
    ``*.num_batches_tracked`` counters (torchvision's published ImageNet files predate them; the encoder's own value
    is kept). File keys the encoder does not have are an error, except ``fc.*`` and, for a stride-16 encoder, the
    ``layer4.*`` it does not build (those are returned). Values are cast to the encoder's dtypes and device.
    Nothing is downloaded and nothing is re-initialised afterwards. Raises :class:`WeightsError`.
    """
    path = Path(path)
    if not isinstance(encoder, ResNetEncoder):
        raise WeightsError(
            f"{path}: torchvision resnet18 weights fit only the RGB ResNetEncoder, not {type(encoder).__name__}"
        )
    if encoder.width_multiplier != 1.0:
        raise WeightsError(
            f"{path}: torchvision resnet18 weights exist only at width 1.0, but the encoder has "
            f"width_multiplier={encoder.width_multiplier:g}; set model.width_multiplier=1.0 or model.rgb_weights=null"
        )
    if encoder.in_channels != 3:
        raise WeightsError(
            f"{path}: torchvision resnet18 weights need 3 input channels, encoder has {encoder.in_channels}"
        )
    if not path.is_file():
        raise WeightsError(
            f"{path}: weights file not found (calibpipe never downloads weights; save torchvision's resnet18 "
            f"ImageNet state dict there, or set model.rgb_weights=null)"
        )
    try:
        loaded = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is the same user error
        raise WeightsError(f"{path}: cannot read as a PyTorch state dict ({type(exc).__name__}: {exc})") from None
    if not isinstance(loaded, Mapping) or not all(isinstance(k, str) for k in loaded):
        raise WeightsError(
            f"{path}: expected a state dict (a mapping of names to tensors), got {type(loaded).__name__}"
        )

    own = encoder.state_dict()
    new_state: dict[str, torch.Tensor] = {}
    missing: list[str] = []
    mismatched: list[str] = []
    for key, target in own.items():
        if key not in loaded:
            if key.endswith(".num_batches_tracked"):
                new_state[key] = target
            else:
                missing.append(key)
            continue
        value = loaded[key]
        if not isinstance(value, torch.Tensor):
            mismatched.append(f"{key} (a {type(value).__name__}, not a tensor)")
        elif tuple(value.shape) != tuple(target.shape):
            mismatched.append(f"{key} (shape {tuple(value.shape)} in the file, {tuple(target.shape)} expected)")
        else:
            new_state[key] = value.to(dtype=target.dtype)
    ignored = tuple(k for k in loaded if k not in own and _ignorable(k, encoder))
    unexpected = [k for k in loaded if k not in own and not _ignorable(k, encoder)]
    problems = []
    if missing:
        problems.append(f"missing key {missing[0]!r}" + (f" and {len(missing) - 1} more" if len(missing) > 1 else ""))
    if mismatched:
        problems.append(
            f"mismatched {mismatched[0]}" + (f" and {len(mismatched) - 1} more" if len(mismatched) > 1 else "")
        )
    if unexpected:
        problems.append(
            f"unexpected key {unexpected[0]!r}" + (f" and {len(unexpected) - 1} more" if len(unexpected) > 1 else "")
        )
    if problems:
        raise WeightsError(f"{path}: not a torchvision resnet18 state dict: " + "; ".join(problems))
    encoder.load_state_dict(new_state, strict=True)
    return ignored
