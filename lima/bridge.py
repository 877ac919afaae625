"""The latent Schroedinger bridge (I2SB, Liu et al. 2023) between the Dreamer's intent and the
Refiner's clean execution latent (paper, Sec. 3.3 and Appendix A).

With accumulated variances sigma_t^2 = int_0^t beta and sigma_bar_t^2 = int_t^1 beta of a beta schedule
(I2SB's symmetric one by default), the posterior between the boundaries X0 (clean) and X1 (intent) is

    q(X_t | X0, X1) = N(mu_t, Sigma_t I),
    mu_t    = sigma_bar_t^2 / (sigma_t^2 + sigma_bar_t^2) X0 + sigma_t^2 / (sigma_t^2 + sigma_bar_t^2) X1,
    Sigma_t = sigma_t^2 sigma_bar_t^2 / (sigma_t^2 + sigma_bar_t^2),

exact at both ends with zero variance there. Training draws X_t from it and regresses X0 (x0
prediction). Sampling starts at X1 (plus sigma1 noise) and steps down a grid of times, each step drawing
from q(X_s | X0_hat, X_t), the Brownian-bridge posterior between 0 and t given the prediction X0_hat.
Boundary Noise Injection (``inject_boundary_noise``) perturbs the intent during training (probability
p_bni, scale gamma) so the Refiner tolerates imperfect Dreamer intents.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import torch

from robots.errors import ConfigError


@dataclass(frozen=True)
class BridgeConfig:
    n_timesteps: int = 1000  # discretization of [0, 1] for the schedule
    beta_max: float = 0.3  # I2SB's beta_max (peak of the symmetric schedule, in its units)
    beta_min: float = 1e-4
    symmetric: bool = True  # I2SB: beta rises to the middle and falls back; False: monotone
    sampling_steps: int = 10  # the paper's N (5 coarse, 15 slow)
    sigma1: float = 0.0  # std of the noise added to X1 when sampling starts
    # scale of each sampling step's posterior noise: 1 draws from q(X_s | X0_hat, X_t) as trained,
    # 0 takes its mean (deterministic, I2SB's OT-ODE-like sampler), between the two scales the std
    sampling_noise: float = 1.0
    p_bni: float = 0.1  # Boundary Noise Injection probability (training; the paper: "small")
    bni_gamma: float = 0.05  # Boundary Noise Injection scale (the paper: gamma << 1)

    def __post_init__(self) -> None:
        if self.n_timesteps < 2 or self.sampling_steps < 1:
            got = (self.n_timesteps, self.sampling_steps)
            raise ConfigError(f"n_timesteps >= 2 and sampling_steps >= 1 required, got {got}")
        if not 0 < self.beta_min < self.beta_max:
            raise ConfigError(f"need 0 < beta_min < beta_max, got {self.beta_min}, {self.beta_max}")
        if not 0 <= self.sampling_noise <= 1:
            raise ConfigError(f"sampling_noise must be in [0, 1], got {self.sampling_noise}")
        if not 0 <= self.p_bni <= 1 or self.bni_gamma < 0 or self.sigma1 < 0:
            got = (self.p_bni, self.bni_gamma, self.sigma1)
            raise ConfigError(f"p_bni in [0, 1], bni_gamma >= 0 and sigma1 >= 0 required, got {got}")


class LatentBridge:
    """Schedule, posterior, training sample and sampler of the latent bridge."""

    def __init__(self, config: BridgeConfig | None = None):
        self.config = c = config or BridgeConfig()
        n = c.n_timesteps
        if c.symmetric:
            half = torch.linspace(c.beta_min**0.5, c.beta_max**0.5, n // 2, dtype=torch.float64) ** 2
            betas = (
                torch.cat([half, half.flip(0)]) if n % 2 == 0 else torch.cat([half, half[-1:], half.flip(0)])
            )
        else:
            betas = torch.linspace(c.beta_min, c.beta_max, n, dtype=torch.float64)
        betas = betas / n  # per-step variance: sigma^2 integrates beta over [0, 1]
        # sigma_t^2 at the grid points t_k = k / n, k = 0..n (exactly 0 at t = 0 and the total at t = 1)
        self.sigma2 = torch.cat([torch.zeros(1, dtype=torch.float64), torch.cumsum(betas, 0)])
        self.total = float(self.sigma2[-1])
        self.sigma_bar2 = self.total - self.sigma2
        self.sigma_bar2[-1] = 0.0

    def _at(self, table: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Linear interpolation of a schedule table at times t in [0, 1]."""
        x = t.to(torch.float64).clamp(0, 1) * (len(table) - 1)
        lo = x.floor().long().clamp(max=len(table) - 2)
        frac = x - lo
        return table[lo] * (1 - frac) + table[lo + 1] * frac

    def variances(self, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(sigma_t^2, sigma_bar_t^2) at times t."""
        s2 = self._at(self.sigma2, t)
        return s2, (self.total - s2).clamp(min=0.0)

    def posterior(
        self, x0: torch.Tensor, x1: torch.Tensor, t: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu_t, Sigma_t) of q(X_t | X0, X1); t has shape (B,)."""
        s2, sb2 = self.variances(t)
        denom = s2 + sb2
        w0, w1, var = sb2 / denom, s2 / denom, s2 * sb2 / denom
        shape = (-1,) + (1,) * (x0.ndim - 1)
        w0, w1, var = (v.to(x0.dtype).reshape(shape) for v in (w0, w1, var))
        return w0 * x0 + w1 * x1, var

    def sample_xt(
        self, x0: torch.Tensor, x1: torch.Tensor, t: torch.Tensor, noise: torch.Tensor | None = None
    ):
        mu, var = self.posterior(x0, x1, t)
        noise = torch.randn_like(x0) if noise is None else noise
        return mu + var.sqrt() * noise

    def inject_boundary_noise(
        self, x1: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Boundary Noise Injection: with probability p_bni per sample, x1 + gamma * eps."""
        c = self.config
        if c.p_bni <= 0 or c.bni_gamma <= 0:
            return x1
        pick = (torch.rand(x1.shape[0], generator=generator, device=x1.device) < c.p_bni).to(x1.dtype)
        eps = torch.randn(x1.shape, generator=generator, device=x1.device, dtype=x1.dtype)
        return x1 + pick.reshape((-1,) + (1,) * (x1.ndim - 1)) * c.bni_gamma * eps

    def training_pair(
        self,
        x0: torch.Tensor,
        x1: torch.Tensor,
        generator: torch.Generator | None = None,
        time_power: float = 1.0,
    ):
        """(X_t, t) for x0-prediction training: t = u ** time_power, u ~ U(0, 1], X_t ~ q(X_t | X0, X1)
        (``time_power`` below 1 puts more of the samples near the prior end).

        Boundary Noise Injection is applied by the caller to the intent itself, before X1 is built from
        it, so that the Refiner's conditioning and its bridge boundary see the same perturbed intent."""
        t = (torch.rand(x0.shape[0], generator=generator, device=x0.device) ** time_power).clamp(min=1e-3)
        noise = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        return self.sample_xt(x0, x1, t, noise), t

    @torch.no_grad()
    def sample(
        self,
        x1: torch.Tensor,
        predict_x0: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """From X1 (+ sigma1 noise) down to X0 in ``steps`` steps; ``predict_x0(x_t, t)`` is the network."""
        steps = steps or self.config.sampling_steps
        x = x1 + self.config.sigma1 * torch.randn(
            x1.shape, generator=generator, device=x1.device, dtype=x1.dtype
        )
        times = torch.linspace(1.0, 0.0, steps + 1, dtype=torch.float64)
        b = x1.shape[0]
        for t, s in itertools.pairwise(times):
            x0_hat = predict_x0(x, torch.full((b,), float(t), device=x1.device))
            if s <= 0:
                return x0_hat
            st2 = float(self._at(self.sigma2, t.reshape(1)))
            ss2 = float(self._at(self.sigma2, s.reshape(1)))
            # q(X_s | X0, X_t) on the bridge from 0: mean X0 + (ss2/st2)(X_t - X0), var ss2 (st2 - ss2) / st2
            mean = x0_hat + (ss2 / st2) * (x - x0_hat)
            var = ss2 * (st2 - ss2) / st2
            if self.config.sampling_noise == 0:
                x = mean
                continue
            eps = torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
            x = mean + self.config.sampling_noise * (var**0.5) * eps
        return x
