"""The soft-argmax keypoint of a feature is where the feature is, and moves with it."""

from __future__ import annotations

import pytest
import torch

from lima.configuration_regression import RegressionConfig
from lima.spatial_softmax import SpatialSoftmax
from robots.errors import ConfigError


def _peak(h: int, w: int, row: int, col: int, height: float = 20.0) -> torch.Tensor:
    x = torch.zeros(1, 1, h, w)
    x[0, 0, row, col] = height
    return x


def test_a_sharp_peak_gives_its_cells_coordinates():
    ss = SpatialSoftmax(16, 12)
    x, y = ss(_peak(16, 12, row=3, col=9))[0].tolist()
    assert x == pytest.approx(-1 + 2 * 9 / 11, abs=1e-4)
    assert y == pytest.approx(-1 + 2 * 3 / 15, abs=1e-4)


def test_the_keypoint_interpolates_between_cells():
    """A feature spread over two neighbouring cells, weighted 3:1, lies a quarter of a cell from the
    stronger: the head can resolve positions finer than the latent grid."""
    ss = SpatialSoftmax(8, 8)
    x = torch.full((1, 1, 8, 8), -30.0)
    x[0, 0, 4, 2] = torch.log(torch.tensor(3.0))
    x[0, 0, 4, 3] = 0.0
    kx, ky = ss(x)[0].tolist()
    cell = 2 / 7
    assert kx == pytest.approx(-1 + 2.25 * cell, abs=1e-4)
    assert ky == pytest.approx(-1 + 4 * cell, abs=1e-4)


def test_channels_give_their_own_keypoints_and_gradients_reach_the_features():
    ss = SpatialSoftmax(8, 8)
    x = torch.cat([_peak(8, 8, 1, 1), _peak(8, 8, 6, 5)], dim=1).requires_grad_(True)  # (1, 2, 8, 8)
    out = ss(x)  # (1, 4): x0, y0, x1, y1
    assert out.shape == (1, 4)
    assert out[0, 0] < 0 and out[0, 2] > 0
    out.sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert ss.log_temperature.grad is not None


def test_the_regression_config_refuses_an_unknown_view_feature():
    with pytest.raises(ConfigError, match="view_features"):
        RegressionConfig(view_features="pooled")
    with pytest.raises(ConfigError, match="keypoints"):
        RegressionConfig(view_features="keypoints", keypoints=0)
