"""LCCNet (Lv et al. 2021), the backbone of the paper, re-implemented from its description and code facts.

Data flow for an input of ``H x W`` (LCCNet: 256 x 512) at width 1.0 and feature stride 32::

    rgb (B,3,H,W) in [0,1] -> ImageNet mean/std -> ResNet-18 (layer4)            -> (B,512,H/32,W/32)  f_rgb
    depth (B,1,H,W) = z/80 -> BN-free 1-ch stem + ResNet-18 stages (layer4)       -> (B,512,H/32,W/32)  f_lidar
    correlation(f_rgb, f_lidar, d=4) -> LeakyReLU(0.1)                            -> (B,81,...)
        [decoder_context "lidar": cat f_lidar (+512 ch), "both": cat f_lidar, f_rgb (+1024); LCCNet: none]
    dense decoder: 5x [conv3x3 (bias) + LeakyReLU(0.1)], outputs 128/128/96/64/32, each output concatenated
        in front of its input                                                     -> (B,529,...)
    flatten (529*8*16 = 67,712) -> dropout -> fc1 512 + LeakyReLU(0.1)            -> fc1 (B,512)
        translation: fc 512->256 + LeakyReLU(0.1) (= translation_feature) -> fc 256->3 (metres)
        rotation:    fc 512->256 + LeakyReLU(0.1) (= rotation_feature)    -> fc 256->4 -> unit quaternion [x,y,z,w]

Every channel / feature count except the 3 and 1 input channels, the ``(2d+1)^2`` correlation channels and the
3 / 4 outputs is :func:`~pipeline.learn.model.resnet.scaled_channels` ``(base, width_multiplier)``.
``feature_stride=16``
takes the features after ``layer3`` instead (``layer4`` is then not built in either encoder; the fc1 input grows
4x at the same input size), ``feature_stride=8`` those after ``layer2`` (neither ``layer3`` nor ``layer4`` built; a
one-pixel image shift is then an eighth of a feature cell instead of a sixteenth).

Output head (``model.head``): ``lccnet`` (LCCNet's) reads the final layers as metres and an unnormalised
quaternion; with PyTorch's default initialisation an untrained network proposes an arbitrary rotation. ``identity``
scales them to the range the network is trained for (:meth:`LCCNet.set_output_range`, set by training and by
:func:`pipeline.learn.model_file.load_model` from the range in ``model.pt``): ``t = max_t * o_t`` and the quaternion
``[sin(max_r / 2) * o_xyz, 1 + o_w]`` normalised, with the final layers initialised within ``+-IDENTITY_INIT`` and zero
biases, so an untrained network proposes almost no correction and its outputs are of order one across the range.

What the prediction means: the *correction* ``C`` of :mod:`pipeline.core.geometry` (``p_cam = C @ p_mis``), as
``translation`` (metres) and ``quaternion_xyzw`` (unit norm, calibpipe's [x, y, z, w] order; the sign is whatever
the network outputs, ``q`` and ``-q`` are the same rotation, so the rotation loss must be sign-invariant). The
training decides the targets; the network only fixes the output layout.

Branch embeddings for the supervised contrastive loss: ``rotation_feature`` and ``translation_feature`` are the
LeakyReLU outputs of the first layer of each branch (the inputs of the final 256->4 / 256->3 layers), ``fc1`` the
shared 512-d layer; none is L2-normalised here (SupCon normalises in the model head; the loss must do it).

Re-using RGB features (the ``b^3`` batch): :meth:`LCCNet.encode_rgb` encodes images once;
:meth:`LCCNet.forward_from_rgb_features` takes those features and one depth image per sample, with an optional
``rgb_index`` saying which image each sample pairs with, so ``b`` images are encoded once for ``b^3`` samples (``b^2``
in an offsets pretraining phase) and the gradient of every composition flows back into the shared encoding.
``forward(rgb, depth)`` is exactly ``forward_from_rgb_features(encode_rgb(rgb), depth)``. With BatchNorm in training
mode the RGB batch statistics are then taken over the ``b`` distinct images instead of their copies; because every
image is repeated equally often (``b^2`` times, ``b`` in a phase) the batch mean and (biased) variance are identical,
only the running-variance update's ``n / (n - 1)`` factor differs.

Deviations from LCCNet's released code (``models/LCCNet.py``), all deliberate:

- RGB normalisation once, inside the model (ImageNet mean/std on an input in [0, 1]); LCCNet normalises in the
  dataset and again with ``(x - 0.45) / 0.225`` in its encoder.
- Pretrained RGB weights (``model.rgb_weights``) are loaded *after* initialisation and kept; LCCNet's Kaiming loop
  overwrites them (see :mod:`pipeline.learn.model.resnet`).
- Quaternion order ``[x, y, z, w]`` (LCCNet: ``[w, x, y, z]``).
- No unused duplicate RGB branch (LCCNet builds one, ~11 M dead parameters), no PWC coarse-to-fine path (unused by
  LCCNet's ``Res_f1`` default), and the correlation is pure PyTorch (:mod:`pipeline.learn.model.correlation`), not the
  FlowNet2 CUDA extension; same definition and normalisation.
- ``width_multiplier`` and ``feature_stride`` 16 and 8 are calibpipe options (1.0 and 32 are LCCNet).
- ``decoder_context`` (default ``none``, LCCNet) is a calibpipe option: ``lidar`` concatenates the LiDAR feature map
  to the correlation before the decoder (``both`` the RGB one too), as PWC-Net's flow estimator sees the features
  beside its cost volume. The correlation alone says how far each cell moved but not how deep it is, and a sideways
  offset moves near cells more than far ones while the rotation about the vertical axis moves all alike; with the
  depth features beside it, a network trained first on offsets alone kept the sideways offset when rotations were
  added (docs/results.md), where LCCNet's decoder traded it for that rotation.
- The fc1 input size is computed from the input size (``C * ceil(H/s) * ceil(W/s)``), which equals LCCNet's
  hard-coded value at 256 x 512; other sizes are checked at ``forward``.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from pipeline.config import Config, ModelConfig
from pipeline.learn.model.correlation import correlation, correlation_channels
from pipeline.learn.model.resnet import (
    LidarResNetEncoder,
    ResNetEncoder,
    init_conv_weights,
    load_torchvision_weights,
    scaled_channels,
)

__all__ = ["DECODER_CHANNELS", "FEATURE_STRIDES", "IMAGENET_MEAN", "IMAGENET_STD", "DenseDecoder", "LCCNet"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DECODER_CHANNELS = (128, 128, 96, 64, 32)  # LCCNet's level-6 dense block at width 1.0
FC1_FEATURES = 512
BRANCH_FEATURES = 256
FEATURE_STRIDES = (8, 16, 32)
DECODER_CONTEXTS = ("none", "lidar", "both")  # index = how many encoder feature maps join the correlation
HEADS = ("lccnet", "identity")  # output layers (module docstring)
IDENTITY_INIT = 1e-3  # the identity head's final layers: weights uniform in +-this, biases 0
LEAKY_SLOPE = 0.1


class DenseDecoder(nn.Module):
    """PWC-style dense block: ``x = cat([leaky(conv_k(x)), x], 1)`` for each 3x3 conv (with bias, no BN)."""

    def __init__(self, in_channels: int, channels: tuple[int, ...]) -> None:
        super().__init__()
        self.convs = nn.ModuleList()
        total = in_channels
        for out in channels:
            self.convs.append(nn.Conv2d(total, out, 3, stride=1, padding=1, bias=True))
            total += out
        self.out_channels = total
        self.act = nn.LeakyReLU(LEAKY_SLOPE)
        init_conv_weights(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for conv in self.convs:
            x = torch.cat([self.act(conv(x)), x], dim=1)
        return x


def _feature_size(size: int, stride: int) -> int:
    """Side of the feature map: each of the log2(stride) stride-2 layers (pad 3 / 1 / 1) maps n to ceil(n / 2)."""
    for _ in range(int(round(math.log2(stride)))):
        size = (size + 1) // 2
    return size


class LCCNet(nn.Module):
    """LCCNet regression network (see the module docstring).

    Args:
        config: :class:`~pipeline.config.ModelConfig` (width_multiplier, max_displacement, rgb_weights, dropout).
        input_size: ``(height, width)`` of both inputs (``PrecomputeConfig.input_height/width``; LCCNet 256 x 512).
        feature_stride: 32 (LCCNet, ``layer4``), 16 (``layer3``) or 8 (``layer2``).
        load_rgb_weights: load ``config.rgb_weights`` when set (False when a checkpoint will be loaded anyway).
    """

    def __init__(
        self,
        config: ModelConfig | None = None,
        input_size: tuple[int, int] = (256, 512),
        feature_stride: int = 32,
        *,
        load_rgb_weights: bool = True,
    ) -> None:
        super().__init__()
        config = config if config is not None else ModelConfig()
        if feature_stride not in FEATURE_STRIDES:
            raise ValueError(f"feature_stride must be one of {FEATURE_STRIDES}, got {feature_stride}")
        height, width = (int(s) for s in input_size)
        if height <= 0 or width <= 0:
            raise ValueError(f"input_size must be two positive integers, got {input_size}")
        w = float(config.width_multiplier)
        self.config = config
        self.input_size = (height, width)
        self.feature_stride = int(feature_stride)
        self.max_displacement = int(config.max_displacement)
        num_stages = int(round(math.log2(feature_stride))) - 1  # 32: layer4, 16: layer3, 8: layer2

        self.register_buffer("rgb_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("rgb_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.rgb_encoder = ResNetEncoder(in_channels=3, width_multiplier=w, num_stages=num_stages)
        self.lidar_encoder = LidarResNetEncoder(in_channels=1, width_multiplier=w, num_stages=num_stages)
        self.corr_act = nn.LeakyReLU(LEAKY_SLOPE)
        corr_channels = correlation_channels(self.max_displacement)
        self.decoder_context = str(config.decoder_context)
        if self.decoder_context not in DECODER_CONTEXTS:
            raise ValueError(f"decoder_context must be one of {DECODER_CONTEXTS}, got {self.decoder_context!r}")
        context_channels = self.lidar_encoder.out_channels * DECODER_CONTEXTS.index(self.decoder_context)
        self.decoder = DenseDecoder(corr_channels + context_channels,
                                    tuple(scaled_channels(c, w) for c in DECODER_CHANNELS))

        self.feature_map_size = (_feature_size(height, feature_stride), _feature_size(width, feature_stride))
        self.flat_features = self.decoder.out_channels * self.feature_map_size[0] * self.feature_map_size[1]
        self.fc1_dim = scaled_channels(FC1_FEATURES, w)
        self.branch_dim = scaled_channels(BRANCH_FEATURES, w)
        self.dropout = nn.Dropout(float(config.dropout))
        self.fc1 = nn.Linear(self.flat_features, self.fc1_dim)
        self.fc1_translation = nn.Linear(self.fc1_dim, self.branch_dim)
        self.fc2_translation = nn.Linear(self.branch_dim, 3)
        self.fc1_rotation = nn.Linear(self.fc1_dim, self.branch_dim)
        self.fc2_rotation = nn.Linear(self.branch_dim, 4)
        self.act = nn.LeakyReLU(LEAKY_SLOPE)
        # Linear layers keep PyTorch's default initialisation (as LCCNet); convolutions are Kaiming fan_in (above).
        self.head = str(getattr(config, "head", "lccnet"))
        if self.head not in HEADS:
            raise ValueError(f"head must be one of {HEADS}, got {self.head!r}")
        # the range the identity head scales to (set_output_range); not saved: model.pt records the range itself
        self.register_buffer("max_translation_m", torch.tensor(1.0), persistent=False)
        self.register_buffer("rotation_half_sine", torch.tensor(1.0), persistent=False)
        if self.head == "identity":
            for layer in (self.fc2_translation, self.fc2_rotation):
                nn.init.uniform_(layer.weight, -IDENTITY_INIT, IDENTITY_INIT)
                nn.init.zeros_(layer.bias)

        self.rgb_weights_loaded: str | None = None
        if load_rgb_weights and config.rgb_weights is not None:
            load_torchvision_weights(self.rgb_encoder, config.rgb_weights)
            self.rgb_weights_loaded = str(Path(config.rgb_weights))

    def set_output_range(self, max_translation_m: float, max_rotation_deg: float) -> LCCNet:
        """The range the ``identity`` head's outputs scale to (no effect on the ``lccnet`` head); returns self."""
        self.max_translation_m.fill_(float(max_translation_m))
        self.rotation_half_sine.fill_(math.sin(math.radians(max_rotation_deg) / 2.0))
        return self

    @classmethod
    def from_config(cls, config: Config, *, load_rgb_weights: bool = True) -> LCCNet:
        """Build from a full :class:`~pipeline.config.Config` (``model`` + ``precompute.input_height/width``;
        ``model.feature_stride`` when that field exists, else 32)."""
        return cls(
            config.model,
            (config.precompute.input_height, config.precompute.input_width),
            feature_stride=int(getattr(config.model, "feature_stride", 32)),
            load_rgb_weights=load_rgb_weights,
        )

    # ----------------------------------------------------------------------------------------------

    def _check(self, name: str, x: torch.Tensor, channels: int) -> None:
        h, w = self.input_size
        if x.dim() != 4 or x.shape[1] != channels or tuple(x.shape[2:]) != (h, w):
            raise ValueError(f"LCCNet: {name} must be (B, {channels}, {h}, {w}), got {tuple(x.shape)}")

    def normalize_rgb(self, rgb: torch.Tensor) -> torch.Tensor:
        """ImageNet mean/std normalisation of an RGB batch in [0, 1] (the only normalisation calibpipe applies)."""
        return (rgb - self.rgb_mean.to(rgb.dtype)) / self.rgb_std.to(rgb.dtype)

    def encode_rgb(self, rgb: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` RGB in [0, 1] -> RGB features ``(B, C, H/s, W/s)`` (normalised inside)."""
        self._check("rgb", rgb, 3)
        return self.rgb_encoder(self.normalize_rgb(rgb))

    def encode_depth(self, depth: torch.Tensor) -> torch.Tensor:
        """``(B, 1, H, W)`` depth image (``z / max_depth``, 0 = empty) -> LiDAR features ``(B, C, H/s, W/s)``."""
        self._check("depth", depth, 1)
        return self.lidar_encoder(depth)

    def forward_from_rgb_features(
        self, rgb_features: torch.Tensor, depth: torch.Tensor, rgb_index: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Run everything after the RGB encoder. ``rgb_index`` (``(B,)`` long, optional) picks, for each depth
        image, its row of ``rgb_features`` (e.g. ``b`` encoded images for a ``b^3`` batch); without it the two
        batches pair row by row."""
        lidar_features = self.encode_depth(depth)
        if rgb_index is not None:
            rgb_features = rgb_features.index_select(0, rgb_index.to(device=rgb_features.device, dtype=torch.long))
        if rgb_features.shape != lidar_features.shape:
            raise ValueError(
                f"LCCNet: RGB features {tuple(rgb_features.shape)} do not pair with LiDAR features "
                f"{tuple(lidar_features.shape)} (pass rgb_index to pair a few images with many depth images)"
            )
        x = self.corr_act(correlation(rgb_features, lidar_features, self.max_displacement))
        if self.decoder_context != "none":
            x = torch.cat([x, lidar_features] + ([rgb_features] if self.decoder_context == "both" else []), dim=1)
        x = self.decoder(x)
        x = self.dropout(torch.flatten(x, 1))
        fc1 = self.act(self.fc1(x))
        translation_feature = self.act(self.fc1_translation(fc1))
        rotation_feature = self.act(self.fc1_rotation(fc1))
        translation = self.fc2_translation(translation_feature)
        rotation = self.fc2_rotation(rotation_feature)
        if self.head == "identity":  # t = max_t o; q = [sin(max_r / 2) o_xyz, 1 + o_w] before normalising
            translation = self.max_translation_m * translation
            rotation = torch.cat([self.rotation_half_sine * rotation[:, :3], 1.0 + rotation[:, 3:]], dim=1)
        quaternion = F.normalize(rotation, dim=1)
        return {
            "translation": translation,
            "quaternion_xyzw": quaternion,
            "rotation_feature": rotation_feature,
            "translation_feature": translation_feature,
            "fc1": fc1,
        }

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> dict[str, torch.Tensor]:
        """``rgb (B, 3, H, W)`` in [0, 1], ``depth (B, 1, H, W)`` -> dict of ``translation (B, 3)``,
        ``quaternion_xyzw (B, 4)``, ``rotation_feature (B, 256w)``, ``translation_feature (B, 256w)``, ``fc1 (B,
        512w)``."""
        return self.forward_from_rgb_features(self.encode_rgb(rgb), depth)
