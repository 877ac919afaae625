"""DiT blocks start as the identity; Dreamer and Refiner shapes for both presets; paper sizes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lima.configuration_lima import LimaConfig, preset
from lima.dit import AdaLNZeroBlock, init_dit_weights
from lima.latent_layout import DREAMER_SLOTS
from lima.modeling_dreamer import FutureDreamer
from lima.modeling_refiner import MotionRefiner


def test_adaln_zero_block_starts_as_identity():
    torch.manual_seed(0)
    block = AdaLNZeroBlock(64, 4)
    init_dit_weights(block)
    x, cond = torch.randn(2, 10, 64), torch.randn(2, 64)
    assert torch.equal(block(x, cond), x)


@pytest.mark.parametrize(
    "variant", [{}, {"refiner_prior": "gaussian_crossattn"}, {"adaptive_modulation": False}]
)
def test_tiny_shapes_and_given_views(variant):
    torch.manual_seed(0)
    cfg = preset("tiny", **variant)
    hw, c = cfg.latent_hw, cfg.latent_channels
    dreamer, refiner = FutureDreamer(cfg), MotionRefiner(cfg)
    z = torch.randn(2, c, 8, hw, hw)
    text = torch.randn(2, 5, cfg.text_dim)
    out = dreamer(z, torch.rand(2), text, torch.tensor([[1, 1, 1, 0, 0], [1, 1, 1, 1, 1]]))
    assert out.shape == z.shape
    views = [DREAMER_SLOTS.index(s) for s in ("left_wrist", "right_wrist", "primary")]
    assert torch.equal(out[:, :, views], z[:, :, views])  # observed views pass through
    r = refiner(torch.randn(2, c, 8, hw, hw), torch.rand(2), out, torch.randn(2, 56))
    assert r.shape == z.shape and torch.isfinite(r).all()
    # zero-initialized outputs: an untrained model predicts zeros for what it denoises
    assert torch.count_nonzero(r) == 0


def test_paper_preset_sizes_on_the_meta_device():
    cfg = preset("paper")
    assert cfg.latent_hw == 28 and cfg.latent_channels == 16
    with torch.device("meta"):
        dreamer, refiner = FutureDreamer(cfg), MotionRefiner(cfg)
    n_d = sum(p.numel() for p in dreamer.parameters())
    n_r = sum(p.numel() for p in refiner.parameters())
    assert 1.8e9 < n_d < 2.4e9, f"Dreamer {n_d / 1e9:.2f}B"
    assert 0.8e9 < n_r < 1.2e9, f"Refiner {n_r / 1e9:.2f}B"
    assert dreamer.embed.tokens == 8 * 14 * 14


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match=r"LimaConfig.image_size = 60"):
        LimaConfig(image_size=60)
    with pytest.raises(ValueError, match=r"LimaConfig.chunk = 32: chunk x action_dim = 1792"):
        LimaConfig(image_size=64)  # an 8x8x16 slot cannot hold a 32 x 56 chunk
    with pytest.raises(ValueError, match="refiner_prior"):
        LimaConfig(refiner_prior="magic")
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")


@pytest.mark.parametrize("variant", [{"refiner_prior": "gaussian_crossattn"}, {"objective": "flow_matching"}])
def test_ablation_inference_paths_run(variant):
    from lima.modeling_lima import LimaModel
    from lima.processor_lima import LimaProcessor

    torch.manual_seed(0)
    cfg = preset("tiny", **variant)
    model = LimaModel(cfg, LimaProcessor(cfg, torch.zeros(56).numpy(), torch.ones(56).numpy()))
    views = {
        c: torch.randn(1, 16, cfg.latent_hw, cfg.latent_hw) for c in ("head", "left_wrist", "right_wrist")
    }
    text, mask = model.text(["stack"])
    z = model.refine(model.dream(views, torch.zeros(1, 56), text, mask), views, torch.zeros(1, 56), steps=3)
    assert model.processor.read_chunk(z).shape == (1, cfg.chunk, 56) and torch.isfinite(z).all()


def test_the_dreamer_is_given_the_state_and_never_the_answer():
    """The state is tiled into the Dreamer's blank slot; the training-time intent is a preliminary
    denoising from noise, so it carries no copy of the recorded chunk."""
    from lima.configuration_lima import preset
    from lima.modeling_lima import LimaModel
    from lima.processor_lima import LimaProcessor

    torch.manual_seed(0)
    cfg = preset("tiny", image_size=64, patch=2, chunk=16, coarse_steps=4, intent_lag=8)
    model = LimaModel(cfg, LimaProcessor(cfg, np.zeros(56), np.ones(56)))
    cams = ("head", "left_wrist", "right_wrist")
    views = {c: torch.randn(2, 16, cfg.latent_hw, cfg.latent_hw) for c in cams}
    state = torch.randn(2, 56)
    seen = []
    model.dreamer.embed.register_forward_hook(lambda mod, args, out: seen.append(args[0].clone()))
    text, mask = model.text(["stack", "stack"])
    model.dream(views, state, text, mask, steps=2)
    blank = model.processor.dream.read_vector(seen[0], "blank", 56)
    torch.testing.assert_close(blank, state)
    with pytest.raises(ValueError, match="needs the"):
        model.dream(views, None, text, mask)
    # two training batches that differ only in the recorded chunk hand the Refiner the same intent
    # (the same generator seed gives the same noise and the same boundary noise in both)
    images = {c: torch.rand(2, 3, 64, 64) for c in ("head", "left_wrist", "right_wrist")}
    batch = {"images": images, "future_images": images, "state": state, "instruction": ["stack"] * 2}

    def intents(m: LimaModel) -> list[torch.Tensor]:
        for p in m.dreamer.final.parameters():  # an untrained final layer is zero: predict something
            torch.nn.init.normal_(p, std=0.05, generator=torch.Generator().manual_seed(3))
        got: list[torch.Tensor] = []
        hook = m.refiner.register_forward_hook(lambda mod, args, out: got.append(args[2].clone()))
        for chunk in (torch.zeros(2, 16, 56), torch.full((2, 16, 56), 3.0)):
            m.losses(batch | {"action": chunk}, torch.Generator().manual_seed(7))
        hook.remove()
        return got

    same = intents(model)
    torch.testing.assert_close(same[0], same[1])
    # the other switch shows what the check detects: the x0 prediction at the Dreamer's own noise level
    # carries the recorded chunk through to the Refiner
    leak_cfg = cfg.replace(refiner_intent="training_sample", intent_lag=0)
    leaky = intents(LimaModel(leak_cfg, LimaProcessor(leak_cfg, np.zeros(56), np.ones(56))))
    assert not torch.allclose(leaky[0], leaky[1])


def test_the_text_encoder_encodes_each_distinct_instruction_once_with_the_same_result():
    from lima.tokenizers import LearnedTextEncoder

    torch.manual_seed(0)
    enc = LearnedTextEncoder(dim=32, max_len=24)
    texts = ["stack the cup", "pack the box", "stack the cup", "stack the cup"]
    seen = []
    hook = enc.encoder.register_forward_hook(lambda m, inp, out: seen.append(out.shape[0]))
    x, mask = enc(texts)
    hook.remove()
    assert seen == [2] and x.shape == (4, 24, 32) and mask.shape == (4, 24)
    alone = [enc([t]) for t in texts]
    for i, (xa, ma) in enumerate(alone):
        assert torch.allclose(x[i], xa[0], atol=1e-5) and torch.equal(mask[i], ma[0])
    # the gradient through the shared rows is the sum of the copies' gradients, as encoded one by one
    w = torch.randn(4, 24, 32)
    (x * w).sum().backward()
    g_shared = enc.embed.weight.grad.clone()
    enc.zero_grad()
    sum((xa[0] * w[i]).sum() for i, (xa, _) in enumerate(alone)).backward()
    assert torch.allclose(g_shared, enc.embed.weight.grad, atol=1e-4)


def test_an_empty_instruction_encodes_to_finite_rows_the_readers_ignore_in_either_mode():
    """An empty text masks every key; PyTorch's inference fast path (eval, no_grad) gave NaN there,
    which the Dreamer's masked mean then spread (NaN * 0). Other rows are untouched by it."""
    from lima.tokenizers import LearnedTextEncoder

    torch.manual_seed(0)
    enc = LearnedTextEncoder(dim=32, max_len=24)
    texts = ["stack the cup", ""]
    x_train, mask = enc(texts)
    enc.eval()
    with torch.no_grad():
        x_fast, mask_fast = enc(texts)
        alone, _ = enc(["stack the cup"])
    assert torch.isfinite(x_train).all() and torch.isfinite(x_fast).all()
    assert torch.equal(mask, mask_fast) and not mask[1].any() and mask[0].sum() == len("stack the cup")
    valid = mask[0]
    assert torch.allclose(x_fast[0][valid], alone[0][valid], atol=1e-5)
    assert torch.allclose(x_train[0][valid], x_fast[0][valid], atol=1e-4)
