"""The age of the Dreamer's intent: sampled in training, measured at run time, undone in the prior.

The runtime refreshes the intent every ``delta_t`` Refiner updates (paper, Sec. 3.4), so between
refreshes the Refiner bridges from an intent computed on an older observation: with 8 of each 32-step
chunk executed and ``delta_t = 4``, 8 to 24 control steps old, and 32 at a refresh while the new intent
is still being computed. Its coarse action prior then starts in the past. Two things keep training and
running the same:

- :class:`LaggedIntentWindows` gives every training item the frame ``t - lag`` its intent is computed
  from (views and state, ``lag`` uniform in ``[0, LimaConfig.intent_lag]``, never before the episode's
  start), so the Refiner learns on the intents it will get;
- :func:`shift_prior` moves the replicated coarse prior ``lag`` steps on (holding its last step), so
  step ``k`` of the prior refers to the same instant as step ``k`` of the chunk. At run time the lag is
  the time between the two observations times the data's frame rate (:func:`lag_steps`).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from recorder.dataset import EpisodeDataset
from robots.errors import ConfigError


class LaggedIntentWindows(torch.utils.data.Dataset):
    """Items of ``windows`` (aligned with ``dataset``'s index) plus ``intent_views`` (the views of frame
    ``t - lag``, as ``views_at(e, t')`` returns them), ``intent_state`` and ``intent_lag``."""

    def __init__(
        self,
        windows: torch.utils.data.Dataset,
        dataset: EpisodeDataset,
        max_lag: int,
        views_at: Callable[[int, int], dict],
    ):
        if max_lag < 0:
            raise ConfigError(f"max_lag must be >= 0, got {max_lag}")
        if len(windows) != len(dataset):
            raise ConfigError(f"windows ({len(windows)} items) and dataset ({len(dataset)}) differ")
        self.windows, self.dataset, self.max_lag, self.views_at = windows, dataset, max_lag, views_at

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i: int) -> dict:
        item = dict(self.windows[i])
        e, t = self.dataset.index[i]
        # the torch RNG: seeded by the trainer, and per worker process by the DataLoader
        lag = min(int(torch.randint(0, self.max_lag + 1, ()).item()), t)
        item["intent_views"] = self.views_at(e, t - lag)
        item["intent_state"] = self.dataset.episodes[e]["state"][t - lag]
        item["intent_lag"] = lag
        return item


def shift_prior(replicated: torch.Tensor, lag: torch.Tensor | None) -> torch.Tensor:
    """(B, K, D) prior whose step ``k`` is the input's step ``min(k + lag_b, K - 1)``; ``lag`` (B,)."""
    if lag is None:
        return replicated
    b, k, d = replicated.shape
    if lag.shape != (b,):
        raise ConfigError(f"lag must be ({b},) control steps, got {tuple(lag.shape)}")
    idx = torch.arange(k, device=replicated.device)[None] + lag.to(replicated.device).long()[:, None]
    idx = idx.clamp(0, k - 1)  # (B, K)
    return replicated.gather(1, idx[..., None].expand(b, k, d))


def lag_steps(t_now: float | None, t_intent: float | None, fps: float, max_lag: int) -> tuple[int, bool]:
    """Control steps between the intent's observation and this one (seconds times ``fps``), clipped
    to ``[0, max_lag]``; the flag says it had to be clipped above (older than anything trained on).
    Without both time stamps the intent counts as fresh."""
    if t_now is None or t_intent is None:
        return 0, False
    lag = max(0, round((t_now - t_intent) * fps))
    return min(lag, max_lag), lag > max_lag
