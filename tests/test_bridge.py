"""The latent Schroedinger bridge against its closed form."""

from __future__ import annotations

import pytest
import torch

from lima.bridge import BridgeConfig, LatentBridge


@pytest.fixture(scope="module")
def bridge():
    return LatentBridge(BridgeConfig())


def test_schedule_and_exact_endpoints(bridge):
    s2, sb2 = bridge.variances(torch.tensor([0.0, 0.5, 1.0]))
    assert s2[0] == 0 and sb2[-1] == 0 and s2[-1] == pytest.approx(bridge.total)
    assert s2[1] == pytest.approx(bridge.total / 2, rel=1e-3)  # the symmetric schedule is balanced
    x0, x1 = torch.randn(4, 16, 8, 3, 3), torch.randn(4, 16, 8, 3, 3)
    mu, var = bridge.posterior(x0, x1, torch.zeros(4))
    assert torch.equal(mu, x0) and torch.count_nonzero(var) == 0
    mu, var = bridge.posterior(x0, x1, torch.ones(4))
    assert torch.allclose(mu, x1) and torch.count_nonzero(var) == 0
    # and sampling at the ends returns the boundaries whatever the noise
    assert torch.allclose(bridge.sample_xt(x0, x1, torch.zeros(4)), x0)
    assert torch.allclose(bridge.sample_xt(x0, x1, torch.ones(4)), x1)


@pytest.mark.parametrize("t", [0.2, 0.5, 0.8])
def test_interior_matches_closed_form_monte_carlo(bridge, t):
    torch.manual_seed(0)
    n = 200_000
    x0, x1 = torch.full((n, 1), 2.0, dtype=torch.float64), torch.full((n, 1), -1.0, dtype=torch.float64)
    tt = torch.full((n,), t)
    xt = bridge.sample_xt(x0, x1, tt)
    s2, sb2 = bridge.variances(torch.tensor([t]))
    s2, sb2 = float(s2), float(sb2)
    mean = sb2 / (s2 + sb2) * 2.0 + s2 / (s2 + sb2) * -1.0
    var = s2 * sb2 / (s2 + sb2)
    assert float(xt.mean()) == pytest.approx(mean, abs=4 * (var / n) ** 0.5)
    assert float(xt.var()) == pytest.approx(var, rel=0.02)


def test_sampler_with_a_perfect_predictor_lands_on_x0(bridge):
    torch.manual_seed(0)
    x0, x1 = torch.randn(3, 16, 8, 2, 2), torch.randn(3, 16, 8, 2, 2)
    out = bridge.sample(x1, lambda xt, t: x0, steps=10)
    assert torch.allclose(out, x0)
    # the trajectory starts at X1: one step with a predictor that returns X1 keeps X1
    assert torch.allclose(bridge.sample(x1, lambda xt, t: x1, steps=1), x1)


def test_boundary_noise_injection_and_training_pairs():
    b = LatentBridge(BridgeConfig(p_bni=1.0, bni_gamma=0.5))
    g = torch.Generator().manual_seed(0)
    x1 = torch.zeros(1000, 8)
    noisy = b.inject_boundary_noise(x1, g)
    assert float(noisy.std()) == pytest.approx(0.5, rel=0.05)
    assert torch.equal(LatentBridge(BridgeConfig(p_bni=0.0)).inject_boundary_noise(x1), x1)  # switched off
    on = LatentBridge(BridgeConfig()).inject_boundary_noise(torch.zeros(4000, 8), g)  # the default: light
    hit = (on.abs().sum(1) > 0).float().mean()
    assert float(hit) == pytest.approx(BridgeConfig().p_bni, abs=0.03) and float(on.abs().max()) < 1.0
    xt, t = b.training_pair(torch.ones(16, 8), x1[:16], g)
    assert xt.shape == (16, 8) and bool(((t > 0) & (t <= 1)).all())
    with pytest.raises(ValueError, match="p_bni"):
        BridgeConfig(p_bni=2.0)


def test_sampling_noise_zero_is_deterministic_and_one_draws_the_posterior():
    x1 = torch.randn(2, 8)
    x0_hat = torch.zeros(2, 8)

    def predictor(xt, t):  # an imperfect network: its x0 guess follows x_t a little
        return x0_hat + 0.3 * xt

    det = LatentBridge(BridgeConfig(sampling_noise=0.0))
    a = det.sample(x1, predictor, steps=6, generator=torch.Generator().manual_seed(1))
    b = det.sample(x1, predictor, steps=6, generator=torch.Generator().manual_seed(2))
    assert torch.equal(a, b)  # no draw at all: the generator does not matter
    sto = LatentBridge(BridgeConfig(sampling_noise=1.0))
    c = sto.sample(x1, predictor, steps=6, generator=torch.Generator().manual_seed(1))
    d = sto.sample(x1, predictor, steps=6, generator=torch.Generator().manual_seed(2))
    assert not torch.allclose(c, d)
    with pytest.raises(ValueError, match="sampling_noise"):
        BridgeConfig(sampling_noise=1.5)
