"""lima.intent_lag: the Refiner trains on intents as old as the runtime hands them over, with the coarse
prior moved on by their age, and the policy measures that age from the observations' time stamps."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lima.batching import collate
from lima.configuration_lima import preset
from lima.intent_lag import LaggedIntentWindows, lag_steps, shift_prior
from lima.latent_cache import LatentWindows, freeze, standardized_cache
from lima.modeling_lima import LimaModel
from lima.policy import Policy
from lima.processor_lima import LimaProcessor
from lima.tokenizers import ConvAutoencoder
from recorder.dataset import EpisodeDataset, WindowConfig

CAMERAS = ["head", "left_wrist", "right_wrist"]


def test_shift_prior_moves_each_row_on_by_its_lag_and_holds_the_last_step():
    prior = torch.arange(2 * 6 * 3, dtype=torch.float32).reshape(2, 6, 3)
    out = shift_prior(prior, torch.tensor([0, 4]))
    assert torch.equal(out[0], prior[0])  # a fresh intent is left alone
    assert torch.equal(out[1, :2], prior[1, 4:]) and torch.equal(out[1, 2:], prior[1, 5:].expand(4, 3))
    assert shift_prior(prior, None) is prior
    with pytest.raises(ValueError, match=r"lag must be \(2,\)"):
        shift_prior(prior, torch.tensor([1, 2, 3]))


def test_lag_steps_converts_seconds_to_control_steps_and_flags_clipping():
    assert lag_steps(1.0, 0.5, 30.0, 24) == (15, False)
    assert lag_steps(2.0, 0.5, 30.0, 24) == (24, True)  # older than anything trained on
    assert lag_steps(0.5, 0.5, 30.0, 24) == (0, False)
    assert lag_steps(None, 0.5, 30.0, 24) == (0, False)  # no time stamps: counts as fresh


@pytest.mark.parametrize("layout", ["tile", "per_step"])
def test_the_bridge_prior_is_the_coarse_action_moved_on_by_the_lag(layout):
    cfg = preset("tiny", image_size=64, patch=2, chunk=16, coarse_steps=4, intent_lag=8, action_layout=layout)
    proc = LimaProcessor(cfg, np.zeros(56), np.ones(56))
    coarse = torch.randn(2, 4, 56)  # (B, coarse_steps, 56), one value per 4 control steps
    z_int = proc.dream.empty(2)
    proc.write_coarse(z_int, coarse)
    views = {c: torch.zeros(2, cfg.latent_channels, cfg.latent_hw, cfg.latent_hw) for c in CAMERAS}
    chunk = proc.read_chunk(proc.bridge_prior(z_int, views, torch.tensor([0, 5])))  # (2, 16, 56)
    steps = coarse.repeat_interleave(4, dim=1)  # (2, 16, 56): the coarse prior along the horizon
    torch.testing.assert_close(chunk[0], steps[0])
    idx = np.minimum(np.arange(16) + 5, 15)
    torch.testing.assert_close(chunk[1], steps[1, idx])
    # relative chunks: a prior relative to the intent's older state, re-referred to the current one
    offset = torch.randn(2, 56)
    moved = proc.read_chunk(proc.bridge_prior(z_int, views, torch.tensor([0, 5]), offset))
    torch.testing.assert_close(moved, chunk + offset[:, None], rtol=1e-5, atol=1e-5)


def test_training_items_carry_the_older_frame_the_intent_is_computed_from(episodes_128):
    ds = EpisodeDataset(episodes_128, WindowConfig(chunk=32, future_offsets=(32,), image_size=128))
    tok = ConvAutoencoder(16)
    freeze(tok)
    cache = standardized_cache(tok, ds)

    def views_at(e, t):
        return {c: cache.get(c, e, t) for c in ds.cameras}

    windows = LaggedIntentWindows(LatentWindows(ds, cache), ds, 12, views_at)
    torch.manual_seed(0)
    lags = []
    for i in range(len(ds)):
        item = windows[i]
        e, t = ds.index[i]
        lag = item["intent_lag"]
        assert 0 <= lag <= min(12, t)  # never before the episode's first frame
        np.testing.assert_array_equal(item["intent_state"], ds.episodes[e]["state"][t - lag])
        assert torch.equal(item["intent_views"]["head"], cache.get("head", e, t - lag))
        assert torch.equal(item["latents"]["head"], cache.get("head", e, t))  # the Refiner's own views
        lags.append(lag)
    assert len(set(lags)) > 5  # drawn, not fixed
    batch = collate([windows[40], windows[41]], ds)
    assert batch["intent_lag"].dtype == torch.long and batch["intent_lag"].shape == (2,)
    assert batch["intent_views"]["right_wrist"].shape == (2, 16, 16, 16)
    assert batch["intent_state"].shape == (2, 56)
    with pytest.raises(ValueError, match="max_lag"):
        LaggedIntentWindows(windows, ds, -1, views_at)
    ds.close()


def test_the_policy_hands_the_refiner_the_age_of_its_cached_intent(monkeypatch):
    """Sim time advances 4 control steps per call; the second Dreamer run is held back until step 5,
    so the Refiner at the refresh (step 4) still uses the intent of step 0: 16 steps old, clipped."""
    cfg = preset("tiny", image_size=64, patch=2, chunk=16, coarse_steps=4, intent_lag=8)
    torch.manual_seed(0)
    model = LimaModel(cfg, LimaProcessor(cfg, np.zeros(56), np.ones(56))).eval()
    state = {"cameras": CAMERAS, "state_mean": np.zeros(56).tolist(), "state_std": np.ones(56).tolist(),
             "fps": 30.0}  # fmt: skip
    with pytest.raises(ValueError, match="fps"):  # the age in steps needs the data's rate
        Policy(model, {k: v for k, v in state.items() if k != "fps"}, "stack")
    policy = Policy(model, state, "stack")
    gate, calls, lags = threading.Event(), [], []
    dream, refine = model.dream, model.refine

    def slow_dream(*a, **kw):
        calls.append(1)
        if len(calls) == 2:
            gate.wait(10.0)
        return dream(*a, **kw)

    def spy_refine(*a, lag=None, **kw):
        lags.append(int(lag.item()))
        return refine(*a, lag=lag, **kw)

    monkeypatch.setattr(model, "dream", slow_dream)
    monkeypatch.setattr(model, "refine", spy_refine)
    rng = np.random.default_rng(0)
    images = {c: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for c in CAMERAS}
    try:
        for k in range(6):
            if k == 5:  # let the refresh of step 4 finish before step 5
                gate.set()
                deadline = time.monotonic() + 10.0
                while len(policy.runtime.stats.dreamer_s) < 2 and time.monotonic() < deadline:
                    time.sleep(0.01)
            obs = SimpleNamespace(images=images, q=np.zeros(56), sim_time=k * 4 / 30.0)
            assert policy.act(obs).shape == (16, 56)
    finally:
        gate.set()
        policy.close()
    assert lags == [0, 4, 8, 8, 8, 4]  # ages 0, 4, 8, 12 and 16 (both clipped to 8), then 4
    assert policy.lag_clipped == 2
