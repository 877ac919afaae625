"""Spatial soft-argmax keypoints: where in a view each learned feature is, as coordinates.

A head that flattens a feature map into a linear layer gives every grid cell its own weights, so
with a hundred demonstrations it learns a hundred placements and averages between them: the blue cup's
position reaches the chunk only through weights that each saw a few episodes. A soft-argmax turns each
feature channel into the expected (x, y) of its activation over the grid (Levine et al. 2016, "End-to-end
training of deep visuomotor policies"; robomimic's and Diffusion Policy's image encoders use it): a cup
that moves two centimetres moves its keypoint by a proportional amount, a quantity the MLP can use
linearly, with sub-cell resolution. On Stack Cup at equal wall clock it did not help the regression
head (0/20, fitting worse at 14 minutes: benchmarks/results/regression_views_stack_cup.md), so it is
an option (``RegressionConfig.view_features``), not the default.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["SpatialSoftmax"]


class SpatialSoftmax(nn.Module):
    """(B, C, h, w) feature map -> (B, 2 C) expected (x, y) per channel, each in [-1, 1].

    The softmax temperature is learned (one per module, started at 1): a sharp softmax is an argmax
    that cannot interpolate between cells, a flat one averages the whole view.
    """

    def __init__(self, height: int, width: int):
        super().__init__()
        ys, xs = torch.meshgrid(
            torch.linspace(-1.0, 1.0, height), torch.linspace(-1.0, 1.0, width), indexing="ij"
        )
        self.register_buffer("grid", torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1), persistent=False)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        attn = torch.softmax(x.reshape(b, c, h * w) / self.log_temperature.exp(), dim=-1)  # (B, C, h w)
        return (attn @ self.grid).reshape(b, 2 * c)  # (B, C, 2) -> (B, 2 C)
