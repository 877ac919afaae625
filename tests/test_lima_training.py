"""LiMA end to end on recorded episodes: latents assembled from data, losses that fall, inference shapes."""

from __future__ import annotations

import sys
from pathlib import Path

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


def test_processor_round_trips_the_chunk(data):
    cfg, ds = data
    proc = LimaProcessor(cfg, ds.action_stats.mean, ds.action_stats.std)
    batch = collate([ds[0], ds[20]], ds)
    views = {c: torch.randn(2, 16, cfg.latent_hw, cfg.latent_hw) for c in ds.cameras}
    x0 = proc.refiner_target(views, views, batch["action"])
    torch.testing.assert_close(proc.read_chunk(x0), batch["action"], rtol=0, atol=0)
    z = proc.dreamer_target(views, views, batch["action"])
    x1 = proc.bridge_prior(z, views)
    # the coarse action prior is replicated along the horizon: step k carries coarse step k // stride
    coarse = batch["action"][:, :: proc.stride]
    torch.testing.assert_close(proc.read_chunk(x1), coarse.repeat_interleave(proc.stride, dim=1))
    un = proc.unnormalize(batch["action"])
    torch.testing.assert_close(un[0, 0].double(), torch.from_numpy(ds[0]["action"][0]), rtol=1e-5, atol=1e-5)


def test_losses_fall_when_fitting_a_few_recorded_frames(data):
    cfg, ds = data
    torch.manual_seed(0)
    model = LimaModel(cfg, LimaProcessor(cfg, ds.action_stats.mean, ds.action_stats.std))
    batch = collate([ds[i] for i in (0, 15, 30, 45)], ds)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(0)
    first = None
    for _ in range(40):
        out = model.losses(batch, g)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        first = first or {k: float(v) for k, v in out.items()}
    last = {k: float(v) for k, v in model.losses(batch, torch.Generator().manual_seed(1)).items()}
    assert last["loss"] < first["loss"] / 2, (first, last)
    assert last["refine"] < first["refine"] / 2 and last["recon"] < first["recon"] / 3, (first, last)
    # inference runs end to end: Dreamer intent -> bridge refinement -> a (K, 56) chunk
    views = model.encode(batch["images"])
    text, mask = model.text(batch["instruction"])
    z_int = model.dream(views, text, mask)
    z = model.refine(z_int, views, batch["state"], steps=cfg.bridge.sampling_steps)
    chunk = model.processor.unnormalize(model.processor.read_chunk(z))
    assert chunk.shape == (4, cfg.chunk, 56) and torch.isfinite(chunk).all()
