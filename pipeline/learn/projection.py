"""Projection heads for the supervised contrastive loss (a calibpipe option, ``scl.projection_dim``).

SupCon (Khosla et al., 2020) contrasts a projection of the encoder's representation, not the representation itself:
a 2-layer MLP ``d -> d -> p`` whose output is L2-normalised for the loss and thrown away after training. The
contrastive gradient then shapes the representation through the projection instead of pulling the regression's
own features into label clusters. MPSCL applies SCL to the branch embeddings directly (``projection_dim: 0``, the
paper's). Shapes: features ``(N, d)`` in, ``(N, p)`` out, one head for the rotation features and one for the
translation features. The heads are training-only: they live beside the network (:class:`ProjectionHeads`),
are saved in the training checkpoint, and are not part of ``model.pt``; each range starts them afresh.
"""

from __future__ import annotations

import torch
from torch import nn


def _mlp(dim: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, out))


class ProjectionHeads(nn.Module):
    """``rotation(features)`` and ``translation(features)``: ``(N, feature_dim) -> (N, projection_dim)``."""

    def __init__(self, feature_dim: int, projection_dim: int) -> None:
        super().__init__()
        if feature_dim < 1 or projection_dim < 1:
            raise ValueError(f"projection heads need positive sizes, got {feature_dim} -> {projection_dim}")
        self.rotation = _mlp(feature_dim, projection_dim)
        self.translation = _mlp(feature_dim, projection_dim)

    def forward(self, rotation_features: torch.Tensor,
                translation_features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.rotation(rotation_features), self.translation(translation_features)
