"""Random latent shifts: whole cells, edge-replicated, the same for a camera's views of one sample."""

from __future__ import annotations

import pytest
import torch

from lima.augment import random_latent_shift


def test_shifts_are_whole_cells_shared_by_the_groups_of_a_camera():
    g = torch.Generator().manual_seed(0)
    b, h = 64, 8
    grid = torch.arange(h * h, dtype=torch.float32).reshape(1, 1, h, h).expand(b, 2, h, h).clone()
    views = {"head": grid, "left_wrist": grid + 1000}
    future = {"head": grid + 0.5, "left_wrist": grid + 1000.5}
    sv, sf = random_latent_shift([views, future], 1, g)
    seen = set()
    for cam in views:
        for i in range(b):
            # the interior of a shifted grid is the original moved by (dy, dx) in {-1, 0, 1}
            found = [
                (dy, dx)
                for dy in (-1, 0, 1)
                for dx in (-1, 0, 1)
                if torch.equal(
                    sv[cam][i, :, 1:-1, 1:-1], views[cam][i, :, 1 + dy : h - 1 + dy, 1 + dx : h - 1 + dx]
                )
            ]
            assert len(found) == 1
            seen.add(found[0])
            # the future view of the same camera and sample moved the same way
            torch.testing.assert_close(sf[cam][i] - 0.5, sv[cam][i], rtol=0, atol=0)
    assert len(seen) == 9  # every offset drawn
    assert torch.equal(views["head"], grid)  # the inputs are not modified


def test_no_shift_is_the_identity_and_negative_is_refused():
    x = [{"head": torch.randn(2, 4, 8, 8)}]
    assert random_latent_shift(x, 0) is x
    with pytest.raises(ValueError, match="max_shift"):
        random_latent_shift(x, -1)
