"""lima.batching: absolute and state-relative action chunks, and their statistics."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lima.batching import collate, relative_action_stats
from recorder.dataset import EpisodeDataset, WindowConfig


@pytest.fixture(scope="module")
def dataset(episodes_64):
    return EpisodeDataset(episodes_64, WindowConfig(chunk=16, future_offsets=(16,), image_size=64))


def test_relative_statistics_are_those_of_every_window(dataset):
    stats = relative_action_stats(dataset, 16)
    deltas = np.concatenate([dataset[i]["action"] - dataset[i]["state"][None] for i in range(len(dataset))])
    np.testing.assert_allclose(stats.mean, deltas.mean(0), atol=1e-9)
    np.testing.assert_allclose(stats.std, np.where(deltas.std(0) < 1e-6, 1.0, deltas.std(0)), atol=1e-9)
    np.testing.assert_allclose(stats.min, deltas.min(0), atol=0)
    np.testing.assert_allclose(stats.max, deltas.max(0), atol=0)


def test_relative_chunks_give_the_recorded_targets_back(dataset):
    stats = relative_action_stats(dataset, 16)
    items = [dataset[0], dataset[len(dataset) // 2]]
    batch = collate(items, dataset, action_stats=stats, relative=True)
    for b, it in enumerate(items):
        back = stats.unnormalize(batch["action"][b].double().numpy()) + it["state"][None]
        np.testing.assert_allclose(back, it["action"], atol=1e-5)
    absolute = collate(items, dataset)
    assert not torch.allclose(absolute["action"], batch["action"])
    with pytest.raises(ValueError, match="relative_action_stats"):
        collate(items, dataset, relative=True)
