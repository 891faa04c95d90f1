"""The LCCNet backbone of calibpipe (PyTorch, written from scratch; device-agnostic).

- :mod:`pipeline.learn.model.resnet` -- ResNet-18 encoders (BasicBlock, layers [2, 2, 2, 2]) whose ``state_dict`` keys
  and shapes are torchvision's ``resnet18`` (minus ``fc``) at width 1.0, the LiDAR variant with LCCNet's BN-free
  1-channel stem, the channel-width rule, and :func:`~pipeline.learn.model.resnet.load_torchvision_weights` for a
  *local* torchvision ImageNet file (never downloads; raises :class:`~pipeline.learn.model.resnet.WeightsError`).
- :mod:`pipeline.learn.model.correlation` -- the PWC-Net/FlowNet cost volume of LCCNet in pure PyTorch
  (``(2d+1)^2`` channels, mean over the feature channels, zero padding), with autograd, on any device.
- :mod:`pipeline.learn.model.lccnet` -- :class:`~pipeline.learn.model.lccnet.LCCNet`: two encoders, correlation, the
  dense decoder, the regression head (translation + unit quaternion ``[x, y, z, w]``) and the branch embeddings the
  supervised contrastive loss consumes; ``encode_rgb`` / ``forward_from_rgb_features`` let the ``b^3`` batch encode each
  distinct image once.
"""

from pipeline.learn.model.correlation import correlation
from pipeline.learn.model.lccnet import IMAGENET_MEAN, IMAGENET_STD, LCCNet
from pipeline.learn.model.resnet import (
    LidarResNetEncoder,
    ResNetEncoder,
    WeightsError,
    load_torchvision_weights,
    scaled_channels,
)

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "LCCNet",
    "LidarResNetEncoder",
    "ResNetEncoder",
    "WeightsError",
    "correlation",
    "load_torchvision_weights",
    "scaled_channels",
]
