"""lima.batching: absolute and state-relative action chunks, and their statistics."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lima.batching import CONSTANT_STD, STD_FLOOR, action_stats, collate, input_stats
from recorder.dataset import EpisodeDataset, WindowConfig


@pytest.fixture(scope="module")
def dataset(episodes_64):
    return EpisodeDataset(episodes_64, WindowConfig(chunk=16, future_offsets=(16,), image_size=64))


def test_relative_statistics_are_those_of_every_window(dataset):
    stats = action_stats(dataset, 16, relative=True)
    deltas = np.concatenate([dataset[i]["action"] - dataset[i]["state"][None] for i in range(len(dataset))])
    np.testing.assert_allclose(stats.mean, deltas.mean(0), atol=1e-9)
    want = np.where(np.ptp(deltas, axis=0) > 0, np.maximum(deltas.std(0), STD_FLOOR), CONSTANT_STD)
    np.testing.assert_allclose(stats.std, want, atol=1e-9)
    np.testing.assert_allclose(stats.min, deltas.min(0), atol=0)
    np.testing.assert_allclose(stats.max, deltas.max(0), atol=0)


def test_relative_chunks_give_the_recorded_targets_back(dataset):
    stats = action_stats(dataset, 16, relative=True)
    items = [dataset[0], dataset[len(dataset) // 2]]
    batch = collate(items, dataset, action_stats=stats, relative=True)
    for b, it in enumerate(items):
        back = stats.unnormalize(batch["action"][b].double().numpy()) + it["state"][None]
        np.testing.assert_allclose(back, it["action"], atol=1e-5)
    absolute = collate(items, dataset)
    assert not torch.allclose(absolute["action"], batch["action"])
    with pytest.raises(ValueError, match="own statistics"):
        collate(items, dataset, relative=True)


def test_a_joint_that_never_moves_is_not_set_wandering(dataset):
    """Output statistics keep a constant joint's std tiny, so the network's output noise on it
    de-normalizes to (almost) nothing; the input statistics' std of 1 would make it radians."""
    stats = action_stats(dataset, 16, relative=False)
    frozen = np.flatnonzero(np.ptp(np.concatenate([ep["action"] for ep in dataset.episodes]), axis=0) == 0)
    assert len(frozen) > 0  # the left arm and hand do not move in Stack Cup
    noise = np.full(56, 0.2)  # a plausible output error, in normalized units
    moved = np.abs(stats.unnormalize(noise) - stats.unnormalize(np.zeros(56)))
    assert moved[frozen].max() <= 0.2 * CONSTANT_STD * (1 + 1e-6)
    np.testing.assert_allclose(stats.std[frozen], CONSTANT_STD)
    trembling = [ep | {"action": ep["action"].copy()} for ep in dataset.episodes]
    rng = np.random.default_rng(0)
    for ep in trembling:  # the idle joints now tremble by 2e-4 rad, as with human-like disturbances
        ep["action"][:, frozen] += rng.normal(0.0, 2e-4, (len(ep["action"]), len(frozen)))
    shaky = action_stats(type("D", (), {"episodes": trembling})(), 16, relative=False)
    np.testing.assert_allclose(shaky.std[frozen], STD_FLOOR)  # floored, not 2e-4: no blown-up noise


def test_state_inputs_of_an_idle_or_trembling_joint_stay_near_zero(dataset):
    """The input std is floored too: a joint that never moves normalizes to 0, and one that only
    trembles (here 1e-4 rad of noise added to a still joint) to a small fraction of its tremor's
    size in radians, not to unit-variance noise."""
    stats = input_stats(dataset)
    states = np.concatenate([ep["state"] for ep in dataset.episodes])
    still = np.flatnonzero(np.ptp(states, axis=0) == 0)
    assert len(still) > 0
    np.testing.assert_allclose(stats.std[still], STD_FLOOR)
    moving = np.flatnonzero(states.std(0) > STD_FLOOR)
    np.testing.assert_allclose(stats.std[moving], states.std(0)[moving], rtol=1e-6)
    tremor = states[:, still[0]] + np.random.default_rng(0).normal(0, 1e-4, len(states))
    x = np.tile(stats.mean, (len(states), 1))
    x[:, still[0]] = tremor
    assert np.abs(stats.normalize(x)[:, still[0]]).max() < 0.1
    batch = collate([dataset[0], dataset[5]], dataset)  # the default is these statistics
    np.testing.assert_allclose(batch["state"][0].numpy(), stats.normalize(dataset[0]["state"]), atol=1e-5)


def test_velocities_come_with_each_item_normalized_and_clipped(dataset, episodes_64):
    """The measured joint velocities reach the batch as recorded, in units of their std (zero mean),
    clipped to +-VELOCITY_LIMIT; the statistics refuse episodes recorded without them."""
    import h5py

    from lima.batching import VELOCITY_LIMIT, VELOCITY_STD_FLOOR, normalize_velocity, velocity_stats

    e, t = dataset.index[len(dataset) // 2]
    with h5py.File(dataset.episodes[e]["path"], "r") as f:
        recorded = f["frames/velocity"][t]
    item = dataset[len(dataset) // 2]
    np.testing.assert_array_equal(item["velocity"], recorded)
    stats = velocity_stats(dataset)
    all_v = np.concatenate([ep["velocity"] for ep in dataset.episodes])
    np.testing.assert_allclose(stats.std, np.maximum(all_v.std(0), VELOCITY_STD_FLOOR))
    np.testing.assert_array_equal(stats.mean, 0.0)
    batch = collate([item], dataset, velocity_stats=stats)
    want = np.clip(recorded / stats.std, -VELOCITY_LIMIT, VELOCITY_LIMIT)
    np.testing.assert_allclose(batch["velocity"][0].numpy(), want, rtol=1e-6, atol=1e-6)
    spike = np.zeros(56)
    spike[40] = 1e3 * stats.std[40]  # a contact's one-tick spike on a finger
    assert normalize_velocity(stats, spike)[40] == VELOCITY_LIMIT
    assert "velocity" not in collate([item], dataset)  # only when asked for
    bare = [ep | {"velocity": None} for ep in dataset.episodes]
    with pytest.raises(ValueError, match="recorded joint velocities"):
        velocity_stats(type("D", (), {"episodes": bare})())
