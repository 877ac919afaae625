"""LiMA end to end on recorded episodes: latents assembled from data, losses that fall, inference shapes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lima.batching import collate
from lima.configuration_lima import preset
from lima.modeling_lima import LimaModel
from lima.processor_lima import LimaProcessor
from recorder.dataset import EpisodeDataset, WindowConfig

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def data(episodes_128):
    cfg = preset("tiny")
    window = WindowConfig(chunk=cfg.chunk, future_offsets=(cfg.chunk,), image_size=cfg.image_size)
    return cfg, EpisodeDataset(episodes_128, window)


@pytest.mark.parametrize("layout", ["tile", "per_step"])
@pytest.mark.parametrize("multi_action_tokens", [True, False])
def test_processor_round_trips_the_chunk(data, multi_action_tokens, layout):
    cfg, ds = data
    cfg = cfg.replace(multi_action_tokens=multi_action_tokens, action_layout=layout)
    proc = LimaProcessor(cfg, ds.action_stats.mean, ds.action_stats.std)
    batch = collate([ds[0], ds[20]], ds)
    views = {c: torch.randn(2, 16, cfg.latent_hw, cfg.latent_hw) for c in ds.cameras}
    x0 = proc.refiner_target(views, views, batch["action"])
    torch.testing.assert_close(proc.read_chunk(x0), batch["action"], rtol=0, atol=0)
    z = proc.dreamer_target(views, views, batch["action"], batch["state"])
    # the state is given to the Dreamer tiled into its blank slot
    torch.testing.assert_close(proc.dream.read_vector(z, "blank", 56), batch["state"], rtol=0, atol=0)
    x1 = proc.bridge_prior(z, views)
    # the coarse action prior is replicated along the horizon: step k carries coarse step k // stride
    coarse = batch["action"][:, :: proc.stride]
    torch.testing.assert_close(proc.read_chunk(x1), coarse.repeat_interleave(proc.stride, dim=1))
    un = proc.unnormalize(batch["action"])
    torch.testing.assert_close(un[0, 0].double(), torch.from_numpy(ds[0]["action"][0]), rtol=1e-5, atol=1e-5)


def test_a_tiny_model_overfits_recorded_frames_and_gives_their_actions_back(episodes_64):
    """Tiny architecture at 64 px with 16-step chunks (so it fits in a test): 250 steps on two frames."""
    torch.manual_seed(0)
    cfg = preset("tiny", image_size=64, patch=2, chunk=16, coarse_steps=4, intent_lag=8)
    ds = EpisodeDataset(
        episodes_64, WindowConfig(chunk=cfg.chunk, future_offsets=(cfg.chunk,), image_size=64)
    )
    model = LimaModel(cfg, LimaProcessor(cfg, ds.action_stats.mean, ds.action_stats.std))
    # the two windows whose actions lie farthest from the mean: the hardest to fit
    mean, std = ds.action_stats.mean, ds.action_stats.std
    spread = [float(np.abs((np.asarray(ds[i]["action"]) - mean) / std).mean()) for i in range(0, len(ds), 3)]
    far = [3 * int(i) for i in np.argsort(spread)[-2:]]
    batch = collate([ds[far[0]], ds[far[1]]], ds)
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    g = torch.Generator().manual_seed(0)

    def chunk_error() -> float:
        with torch.no_grad():
            views = model.encode(batch["images"])
            text, mask = model.text(batch["instruction"])
            z_int = model.dream(views, batch["state"], text, mask, torch.Generator().manual_seed(1))
            z = model.refine(z_int, views, batch["state"], torch.Generator().manual_seed(2))
            return float((model.processor.read_chunk(z) - batch["action"]).abs().mean())

    before = chunk_error()
    first = None
    for _ in range(250):
        out = model.losses(batch, g)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        first = first or float(out["loss"].detach())
    last = float(model.losses(batch, torch.Generator().manual_seed(5))["loss"].detach())
    after = chunk_error()
    assert last < first / 10, (first, last)
    # the sampled chunk (Dreamer intent -> bridge) returns the recorded actions: mean error in units of
    # the actions' standard deviation
    # ... and far better than knowing only the mean action (0 in normalized units), which an untrained model
    # with these near-mean demonstrations already comes close to
    mean_only = float(batch["action"].abs().mean())
    assert after < 0.1 and after < before / 5 and after < mean_only / 5, (before, after, mean_only)
    chunk = model.processor.unnormalize(model.processor.read_chunk(model.refine(
        model.dream(model.encode(batch["images"]), batch["state"], *model.text(batch["instruction"])),
        model.encode(batch["images"]), batch["state"])))  # fmt: skip
    assert chunk.shape == (2, cfg.chunk, 56) and torch.isfinite(chunk).all()
