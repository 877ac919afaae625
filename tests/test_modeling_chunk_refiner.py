"""The chunk Refiner keeps the DiT Refiner's contract (layout in, layout out), and ``dreamer_batch``
trains the Dreamer on the batch's first samples only."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lima.configuration_lima import preset
from lima.latent_layout import DREAMER_SLOTS, REFINER_SLOTS
from lima.modeling_chunk_refiner import ChunkRefiner
from lima.modeling_lima import LimaModel
from lima.processor_lima import LimaProcessor
from robots.errors import ConfigError

# the joints that move in the data: the right arm and the right hand (as in Stack Cup)
STD = np.full(56, 1e-6)
STD[6:12], STD[34:56] = 0.3, 0.5


def _model(**kw) -> LimaModel:
    cfg = preset("tiny", refiner_arch="chunk_mlp", patch=8, chunk_hidden=64, chunk_conv_width=8, **kw)
    return LimaModel(cfg, LimaProcessor(cfg, np.zeros(56), STD))


def test_it_predicts_the_chunk_and_passes_the_rest_through():
    torch.manual_seed(0)
    model = _model()
    refiner = model.refiner
    assert isinstance(refiner, ChunkRefiner)
    cfg = model.config
    shape = (2, cfg.latent_channels, 8, cfg.latent_hw, cfg.latent_hw)
    z_t, z_int = torch.randn(shape), torch.randn(shape)
    x0 = refiner(z_t, torch.rand(2), z_int, torch.randn(2, 56))
    assert x0.shape == z_t.shape
    views = [REFINER_SLOTS.index(s) for s in ("blank", "left_wrist", "right_wrist", "primary")]
    assert torch.equal(x0[:, :, views], z_t[:, :, views])  # the given slots are the input's
    future = REFINER_SLOTS.index("primary_future")
    assert torch.equal(x0[:, :, future], z_int[:, :, DREAMER_SLOTS.index("primary_future")])
    chunk = model.processor.read_chunk(x0)  # (B, K, 56)
    moving = torch.as_tensor(STD > 1e-3)
    assert torch.count_nonzero(chunk[..., ~moving]) == 0  # joints that never moved are held
    assert torch.count_nonzero(chunk[..., moving]) > 0
    x0.square().mean().backward()
    assert refiner.conv[0].weight.grad.abs().sum() > 0  # the views reach the prediction


def _batch(b: int, cfg, generator: torch.Generator) -> dict:
    def views():
        return {c: torch.randn(b, 16, cfg.latent_hw, cfg.latent_hw, generator=generator)
                for c in ("left_wrist", "right_wrist", "head")}  # fmt: skip

    return {
        "latents": views(), "future_latents": views(), "state": torch.randn(b, 56, generator=generator),
        "action": torch.randn(b, cfg.chunk, 56, generator=generator),
        "action_is_pad": torch.zeros(b, cfg.chunk, dtype=torch.bool), "instruction": ["stack"] * b,
    }  # fmt: skip


def test_dreamer_batch_leaves_the_dreamers_loss_to_the_first_samples():
    torch.manual_seed(0)
    model = _model(dreamer_batch=2, latent_shift=0, intent_lag=0)
    cfg = model.config
    batch = _batch(4, cfg, torch.Generator().manual_seed(1))
    other = dict(batch, action=batch["action"].clone())
    other["action"][2:] += 1.0  # only the samples past the Dreamer's two differ
    a = model.losses(batch, torch.Generator().manual_seed(2))
    b = model.losses(other, torch.Generator().manual_seed(2))
    assert torch.equal(a["dream"], b["dream"])
    assert not torch.equal(a["refine"], b["refine"])  # the Refiner learns on all four
    whole = _model(latent_shift=0, intent_lag=0)  # without it the Dreamer learns on every sample
    c = whole.losses(batch, torch.Generator().manual_seed(2))
    d = whole.losses(other, torch.Generator().manual_seed(2))
    assert not torch.equal(c["dream"], d["dream"])


def test_config_refusals_name_the_field():
    with pytest.raises(ConfigError, match="refiner_arch"):
        preset("tiny", refiner_arch="mlp")
    with pytest.raises(ConfigError, match="dreamer_batch"):
        preset("tiny", dreamer_batch=-1)
    with pytest.raises(ConfigError, match="dreamer_batch"):
        preset("tiny", dreamer_batch=8, refiner_intent="training_sample", intent_lag=0)


@pytest.mark.parametrize("arch", ["chunk_mlp", "dit"])
def test_a_refiner_with_the_velocity_input_reads_it_and_refuses_to_go_without(arch):
    """``velocity_input``: the Refiner's loss and its refined chunk depend on the joint velocities given
    beside the state, and a batch or a call without them is refused (a zero would read as "at rest")."""
    torch.manual_seed(0)
    kw = {"chunk_hidden": 64, "chunk_conv_width": 8} if arch == "chunk_mlp" else {}
    cfg = preset("tiny", refiner_arch=arch, patch=8, latent_shift=0, intent_lag=0, velocity_input=True, **kw)
    model = LimaModel(cfg, LimaProcessor(cfg, np.zeros(56), STD)).eval()
    with torch.no_grad():  # the DiT's adaLN-Zero layers start at zero, which hides every condition
        for p in model.refiner.parameters():
            if not p.any():
                p.normal_(0.0, 0.02)
    batch = _batch(2, cfg, torch.Generator().manual_seed(1))
    with pytest.raises(ConfigError, match="velocities"):
        model.losses(batch, torch.Generator().manual_seed(2))
    qd = torch.randn(2, 56, generator=torch.Generator().manual_seed(3))
    a = model.losses(dict(batch, velocity=qd), torch.Generator().manual_seed(2))
    b = model.losses(dict(batch, velocity=qd + 1.0), torch.Generator().manual_seed(2))
    assert torch.equal(a["dream"], b["dream"])  # the Dreamer keeps the state alone
    assert not torch.equal(a["refine"], b["refine"])
    views = {c: v[:1] for c, v in batch["latents"].items()}
    shape = (1, cfg.latent_channels, 8, cfg.latent_hw, cfg.latent_hw)
    z_int = torch.randn(shape, generator=torch.Generator().manual_seed(4))
    state = batch["state"][:1]

    def refined(v):
        return model.refine(z_int, views, state, torch.Generator().manual_seed(5), velocity=v)

    assert not torch.equal(refined(qd[:1]), refined(qd[:1] + 1.0))
    with pytest.raises(ConfigError, match="velocities"):
        model.refine(z_int, views, state, torch.Generator().manual_seed(5))


def test_its_sampler_predicts_as_forward_with_the_views_read_once():
    torch.manual_seed(0)
    model = _model(object_aux=1.0, object_dims=6)
    refiner = model.refiner
    cfg = model.config
    shape = (2, cfg.latent_channels, 8, cfg.latent_hw, cfg.latent_hw)
    given, z_int, state = torch.randn(shape), torch.randn(shape), torch.randn(2, 56)
    calls = []
    hook = refiner.conv.register_forward_hook(lambda *a: calls.append(1))
    predict, read = refiner.sampler(given, z_int, state)
    assert read.shape == (2, 6)  # the read-out's placing, once
    for t in (1.0, 0.5, 0.1):  # bridge states that differ from ``given`` only in the action slots
        z_t = given.clone()
        model.processor.write_chunk(z_t, torch.randn(2, cfg.chunk, 56))
        tt = torch.full((2,), t)
        assert torch.allclose(predict(z_t, tt), refiner(z_t, tt, z_int, state), atol=1e-6)
    hook.remove()
    assert len(calls) == 1 + 3  # the sampler's views once, then forward's once a call; predict's none


def test_objects_handed_to_refine_replace_the_read_outs_placing_where_given():
    torch.manual_seed(0)
    model = _model(object_aux=1.0, object_dims=6).eval()
    cfg = model.config
    batch = _batch(1, cfg, torch.Generator().manual_seed(1))
    shape = (1, cfg.latent_channels, 8, cfg.latent_hw, cfg.latent_hw)
    z_int = torch.randn(shape, generator=torch.Generator().manual_seed(4))

    def refined(objects=None):
        return model.refine(z_int, batch["latents"], batch["state"], torch.Generator().manual_seed(5),
                            objects=objects, return_objects=True)  # fmt: skip

    own, read = refined()
    assert read.shape == (1, 6)  # metres: two objects' xyz
    nan = torch.full((1, 6), float("nan"))
    assert torch.equal(refined(nan)[0], own)  # NaN: the read-out's own placing stands
    assert torch.allclose(refined(read)[0], own, atol=1e-5)  # its own placing handed back
    moved = read.clone()
    moved[0, 3:] += 0.05  # the second object only
    other, read_again = refined(moved)
    assert not torch.allclose(other, own, atol=1e-5)
    assert torch.equal(read_again, read)  # what comes back is what the read-out placed
    with pytest.raises(ConfigError, match="objects of shape"):
        refined(torch.zeros(1, 3))
    plain = _model()
    with pytest.raises(ConfigError, match="chunk Refiner with object_aux only"):
        plain.refine(z_int, batch["latents"], batch["state"], return_objects=True)


def test_teacher_forcing_keeps_the_action_loss_off_the_read_out():
    """``object_teacher``: the Refiner's MLP gets the recorded positions (with noise), so the read-out's
    gradient is its own loss's alone and does not change with the actions."""

    def readout_grad(model, batch) -> torch.Tensor:
        model.train()
        model.zero_grad()
        model.losses(batch, torch.Generator().manual_seed(2))["loss"].backward()
        return model.refiner.object_readout.weight.grad.clone()

    cfg_kw = dict(object_aux=1.0, object_dims=6, latent_shift=0, intent_lag=0)
    batch = _batch(4, _model(**cfg_kw).config, torch.Generator().manual_seed(1))
    batch["objects"] = torch.randn(4, 6, generator=torch.Generator().manual_seed(3)) * 0.1
    other = dict(batch, action=batch["action"] + 1.0)  # the same views and objects, other actions
    for teacher, same in ((0.003, True), (0.0, False)):
        torch.manual_seed(0)
        model = _model(object_teacher=teacher, **cfg_kw)
        a, b = readout_grad(model, batch), readout_grad(model, other)
        assert torch.allclose(a, b, atol=1e-7) is same, teacher
    with pytest.raises(ConfigError, match="object_teacher"):
        _model(object_teacher=0.003)  # no read-out to teach
