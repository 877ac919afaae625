"""From recorder dataset items to LiMA training batches (tensors, normalized).

Actions are either absolute joint targets or, with ``relative_actions``, targets relative to the state
at the chunk's start (``action[t + k] - state[t]``): the network then predicts the motion from the
current pose instead of rebuilding the pose itself to 0.01 rad on every output.
"""

from __future__ import annotations

import numpy as np
import torch

from recorder.dataset import EpisodeDataset, NormStats
from robots.errors import ConfigError

# rad: the least std a joint is normalized by, inputs and outputs alike. A joint whose recorded motion is
# smaller (only tremor and glove noise, as on the idle hand of a one-handed task) is not blown up into
# unit-variance noise for the network to predict or to read: with 1e-6, 100 human-like Stack Cup
# demonstrations (left arm std 2e-4 rad, left hand 5e-3 rad) took a trained run's loss from 0.05 to 0.38,
# the idle side's noise now half the targets. An output error of 0.1 on such a joint is 1 mrad.
STD_FLOOR = 0.01
# rad: the output std of a joint the demonstrations never moved at all, so that it is held exactly
CONSTANT_STD = 1e-6


def action_stats(dataset: EpisodeDataset, chunk: int, relative: bool) -> NormStats:
    """Normalization of the policy's outputs: statistics of the absolute actions, or of
    ``action[t + k] - state[t]`` over every window (k < chunk, padded as the dataset pads: past the end
    the last action repeats).

    A joint that hardly moves keeps the std ``STD_FLOOR``, one that never moved ``CONSTANT_STD``:
    de-normalizing maps the network's small errors on them to milliradians or to nothing, so a hand
    that stayed still in the demonstrations is not set wandering by a tenth of a radian of output
    noise."""
    total, total2, n = np.zeros(56), np.zeros(56), 0
    lo, hi = np.full(56, np.inf), np.full(56, -np.inf)
    for ep in dataset.episodes:
        state, action = ep["state"].astype(np.float64), ep["action"].astype(np.float64)
        if relative:
            last = len(action) - 1
            idx = np.minimum(np.arange(len(state))[:, None] + np.arange(chunk)[None], last)  # (N, K)
            flat = (action[idx] - state[:, None]).reshape(-1, action.shape[-1])  # (N K, 56)
        else:
            flat = action
        total += flat.sum(0)
        total2 += (flat**2).sum(0)
        n += len(flat)
        lo, hi = np.minimum(lo, flat.min(0)), np.maximum(hi, flat.max(0))
    mean = total / n
    std = np.sqrt(np.maximum(total2 / n - mean**2, 0.0))
    std = np.where(hi > lo, np.maximum(std, STD_FLOOR), CONSTANT_STD)
    return NormStats(mean, std, lo, hi)


def input_stats(dataset: EpisodeDataset) -> NormStats:
    """Normalization of the policy's state input: the recorded states' mean and std, the std floored
    at ``STD_FLOOR`` (the dataset's own statistics give a constant joint a std of 1, and a joint that
    only trembles its tremor's std)."""
    states = np.concatenate([ep["state"] for ep in dataset.episodes]).astype(np.float64)
    return NormStats(states.mean(0), np.maximum(states.std(0), STD_FLOOR), states.min(0), states.max(0))


# a measured velocity is read in units of its recorded std, floored here (rad/s): a joint that never
# moved must not turn its numerical noise into a large input
VELOCITY_STD_FLOOR = 0.05
# normalized units: the most a velocity input may read. Contacts spike the measured velocity of a blocked
# finger far past its recorded spread for one tick; clipping keeps such a tick from dominating the input
VELOCITY_LIMIT = 5.0


def velocity_stats(dataset: EpisodeDataset) -> NormStats:
    """Normalization of the measured joint velocities (a policy input): zero mean, the recorded std
    floored at ``VELOCITY_STD_FLOOR``. Refuses a dataset with an episode recorded without them."""
    missing = [str(ep["path"]) for ep in dataset.episodes if ep.get("velocity") is None]
    if missing:
        raise ConfigError(f"velocity input needs recorded joint velocities; {len(missing)} episode(s) "
                          f"have none, e.g. {missing[0]}")  # fmt: skip
    v = np.concatenate([ep["velocity"] for ep in dataset.episodes]).astype(np.float64)
    zero = np.zeros(v.shape[1])
    return NormStats(zero, np.maximum(v.std(0), VELOCITY_STD_FLOOR), v.min(0), v.max(0))


def normalize_velocity(stats: NormStats, qd: np.ndarray) -> np.ndarray:
    """Velocities in units of their recorded std, clipped to +-``VELOCITY_LIMIT``."""
    return np.clip(stats.normalize(np.asarray(qd, np.float64)), -VELOCITY_LIMIT, VELOCITY_LIMIT)


# normalized units: the most a re-referencing offset may move a joint's prior (a joint held nearly
# constant has a tiny std, and state noise on it must not blow its prior up)
OFFSET_LIMIT = 10.0


def intent_offset(intent_state: np.ndarray, state: np.ndarray, std: np.ndarray) -> np.ndarray:
    """(intent's state - current state) / action std: added to a relative coarse prior computed from an
    older frame, it makes the prior relative to the current state (both are ``action - state``)."""
    off = (np.asarray(intent_state, np.float64) - np.asarray(state, np.float64)) / std
    return np.clip(off, -OFFSET_LIMIT, OFFSET_LIMIT)


def collate(
    items: list[dict],
    dataset: EpisodeDataset,
    action_stats: NormStats | None = None,
    relative: bool = False,
    state_stats: NormStats | None = None,
    velocity_stats: NormStats | None = None,
) -> dict:
    """Stack dataset items: images in [0, 1] as (B, 3, H, W) per camera (or, for items from
    :class:`lima.latent_cache.LatentWindows`, cached view latents as (B, C, h, w) float32 per camera);
    state and action normalized (with ``relative``, the action relative to the item's state,
    normalized by ``action_stats``). Items from :class:`lima.intent_lag.LaggedIntentWindows` also give
    ``intent_views`` (as the views), ``intent_state`` (normalized) and ``intent_lag`` (B,) long. With
    ``velocity_stats`` the batch also holds the measured joint velocities (normalized, clipped)."""
    st = state_stats or input_stats(dataset)  # the trainer passes it once instead of per batch
    ac = action_stats or dataset.action_stats
    if relative and action_stats is None:
        raise ConfigError("relative actions need their own statistics (action_stats(..., relative=True))")

    def imgs(key: str, future: bool) -> dict[str, torch.Tensor]:
        out = {}
        for cam in dataset.cameras:
            arr = np.stack([it[key][cam][0] if future else it[key][cam] for it in items])  # (B, H, W, 3)
            out[cam] = torch.from_numpy(arr).permute(0, 3, 1, 2).float() / 255.0
        return out

    def action(it: dict) -> np.ndarray:
        a = np.asarray(it["action"], np.float64)
        return ac.normalize(a - np.asarray(it["state"], np.float64)[None] if relative else a)

    def latents(key: str, future: bool) -> dict[str, torch.Tensor]:
        return {cam: torch.stack([it[key][cam][0] if future else it[key][cam] for it in items]).float()
                for cam in dataset.cameras}  # fmt: skip

    if "latents" in items[0]:
        views = {"latents": latents("latents", False), "future_latents": latents("future_latents", True)}
    else:
        views = {"images": imgs("images", False), "future_images": imgs("future_images", True)}
    if "intent_lag" in items[0]:  # lima.intent_lag: the frame the Refiner's intent is computed from
        views["intent_views"] = (
            latents("intent_views", False) if "latents" in items[0] else imgs("intent_views", False)
        )
        views["intent_state"] = torch.from_numpy(
            np.stack([st.normalize(it["intent_state"]) for it in items])
        ).float()
        views["intent_lag"] = torch.tensor([it["intent_lag"] for it in items], dtype=torch.long)
        if relative:  # the intent's prior is relative to its own, older state: re-refer it to this one
            views["intent_offset"] = torch.from_numpy(
                np.stack([intent_offset(it["intent_state"], it["state"], ac.std) for it in items])
            ).float()
    if velocity_stats is not None:
        if not all("velocity" in it for it in items):
            raise ConfigError("velocity input needs recorded joint velocities; an item has none")
        views["velocity"] = torch.from_numpy(
            np.stack([normalize_velocity(velocity_stats, it["velocity"]) for it in items])
        ).float()
    if "objects" in items[0] and all("objects" in it for it in items):  # metres, world frame
        views["objects"] = torch.from_numpy(np.stack([it["objects"] for it in items])).float()
    return {
        **views,
        "state": torch.from_numpy(np.stack([st.normalize(it["state"]) for it in items])).float(),
        "action": torch.from_numpy(np.stack([action(it) for it in items])).float(),
        "action_is_pad": torch.from_numpy(np.stack([it["action_is_pad"] for it in items])),
        "instruction": [it["instruction"] for it in items],
    }
