"""DiT building blocks shared by the Future Dreamer and the Motion Refiner (after Peebles & Xie's DiT).

Tokens come from patchifying every slot of a (B, C, N_slot, H, W) latent; each block is
self-attention + MLP with AdaLN-Zero modulation from a conditioning vector (diffusion time plus
language for the Dreamer, plus robot state for the Refiner). The modulation layers start at zero, so
every block starts as the identity — the one explicit initialization is in :func:`init_dit_weights`.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from robots.errors import ConfigError


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


class TimestepEmbedder(nn.Module):
    """Scalar diffusion time t in [0, 1] -> (B, D) via sinusoidal features and an MLP."""

    def __init__(self, dim: int, freq_dim: int = 256):
        super().__init__()
        self.freq_dim = freq_dim
        self.mlp = nn.Sequential(nn.Linear(freq_dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.freq_dim // 2
        freqs = torch.exp(-math.log(10_000) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
        args = 1000.0 * t.float()[:, None] * freqs[None]  # (B, half)
        return self.mlp(torch.cat([torch.cos(args), torch.sin(args)], dim=-1))  # (B, D)


class SlotPatchEmbed(nn.Module):
    """(B, C, S, H, W) -> (B, S * H/p * W/p, D) tokens, with learned slot and position embeddings."""

    def __init__(self, channels: int, slots: int, height: int, width: int, patch: int, dim: int):
        super().__init__()
        if height % patch or width % patch:
            raise ConfigError(f"latent {height}x{width} is not divisible by patch {patch}")
        self.c, self.s, self.h, self.w, self.p = channels, slots, height, width, patch
        self.proj = nn.Linear(channels * patch * patch, dim)
        self.per_slot = (height // patch) * (width // patch)
        self.pos = nn.Parameter(torch.zeros(1, slots * self.per_slot, dim))

    @property
    def tokens(self) -> int:
        return self.s * self.per_slot

    def patchify(self, z: torch.Tensor) -> torch.Tensor:
        b, c, s, h, w = z.shape
        p = self.p
        x = z.reshape(b, c, s, h // p, p, w // p, p)  # (B, C, S, h, p, w, p)
        x = x.permute(0, 2, 3, 5, 1, 4, 6)  # (B, S, h, w, C, p, p)
        return x.reshape(b, s * (h // p) * (w // p), c * p * p)  # (B, T, C p p)

    def unpatchify(self, x: torch.Tensor) -> torch.Tensor:
        b, p = x.shape[0], self.p
        hp, wp = self.h // p, self.w // p
        x = x.reshape(b, self.s, hp, wp, self.c, p, p).permute(0, 4, 1, 2, 5, 3, 6)  # (B, C, S, h, p, w, p)
        return x.reshape(b, self.c, self.s, self.h, self.w)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.proj(self.patchify(z)) + self.pos  # (B, T, D)


class AdaLNZeroBlock(nn.Module):
    """Self-attention and MLP, each gated and modulated by (shift, scale, gate) from the condition."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0, cond_dim: int | None = None):
        super().__init__()
        if dim % heads:
            raise ConfigError(f"width {dim} is not divisible by {heads} heads")
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, dim))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(cond_dim or dim, 6 * dim))

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        s1, c1, g1, s2, c2, g2 = self.ada(cond).chunk(6, dim=-1)  # each (B, D)
        h = modulate(self.norm1(x), s1, c1)  # (B, T, D)
        x = x + g1.unsqueeze(1) * self.attn(h, h, h, need_weights=False)[0]
        x = x + g2.unsqueeze(1) * self.mlp(modulate(self.norm2(x), s2, c2))
        return x  # (B, T, D)


class FinalLayer(nn.Module):
    """AdaLN-modulated projection from tokens back to latent patches."""

    def __init__(self, dim: int, out_per_token: int, cond_dim: int | None = None):
        super().__init__()
        self.norm = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(cond_dim or dim, 2 * dim))
        self.linear = nn.Linear(dim, out_per_token)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        shift, scale = self.ada(cond).chunk(2, dim=-1)
        return self.linear(modulate(self.norm(x), shift, scale))  # (B, T, C p p)


def init_dit_weights(module: nn.Module) -> None:
    """The one explicit initialization: Xavier linears, zeroed AdaLN and output layers (identity start)."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    for m in module.modules():
        if isinstance(m, AdaLNZeroBlock | FinalLayer):
            nn.init.zeros_(m.ada[-1].weight)
            nn.init.zeros_(m.ada[-1].bias)
        if isinstance(m, FinalLayer):
            nn.init.zeros_(m.linear.weight)
            nn.init.zeros_(m.linear.bias)
        if isinstance(m, SlotPatchEmbed):
            nn.init.normal_(m.pos, std=0.02)
