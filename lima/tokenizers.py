"""The visual tokenizer and the text encoder :class:`~lima.modeling_lima.LimaModel` is built with.

- :class:`ConvAutoencoder`: a small convolutional autoencoder giving C=16 latents at 8x spatial
  downsampling, standardized per channel. ``lima train`` trains it alone on the recorded frames, then
  freezes it (``lima.latent_cache``), or with ``--joint-tokenizer`` trains it with the policy. It stands
  in for the paper's frozen Wan2.1 VAE, which has the same latent shape.
- :class:`LearnedTextEncoder`: bytes -> embeddings -> a 2-layer Transformer, learned with the policy,
  in place of the paper's T5-XXL.

The paper's pretrained Wan2.1 VAE and T5 are not wired in: their weights cannot be fetched here and no
package ships a small model of either to test them against (``docs/design_notes.md``).
"""

from __future__ import annotations

import torch
from torch import nn

from robots.errors import ConfigError

__all__ = ["ConvAutoencoder", "LearnedTextEncoder"]


class ConvAutoencoder(nn.Module):
    """(B, 3, H, W) in [0, 1] -> (B, C, H/8, W/8) latents -> (B, 3, H, W)."""

    def __init__(self, latent_channels: int = 16, width: int = 32):
        super().__init__()
        w = width

        def down(i, o):
            return nn.Sequential(nn.Conv2d(i, o, 4, 2, 1), nn.GroupNorm(8, o), nn.SiLU())

        def up(i, o):
            return nn.Sequential(nn.ConvTranspose2d(i, o, 4, 2, 1), nn.GroupNorm(8, o), nn.SiLU())

        self.encoder = nn.Sequential(
            down(3, w), down(w, 2 * w), down(2 * w, 4 * w), nn.Conv2d(4 * w, latent_channels, 1)
        )
        self.decoder = nn.Sequential(
            nn.Conv2d(latent_channels, 4 * w, 1),
            up(4 * w, 2 * w),
            up(2 * w, w),
            up(w, w),
            nn.Conv2d(w, 3, 3, 1, 1),
        )
        self.latent_channels = latent_channels
        # per-channel standardization of the latents (like a VAE's scaling factor): fitted on the
        # recorded frames when the tokenizer is frozen, so the diffusion sees unit-scale view latents
        # as it sees unit-scale noise; identity until then
        self.register_buffer("latent_shift", torch.zeros(latent_channels))
        self.register_buffer("latent_scale", torch.ones(latent_channels))

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3 or images.shape[2] % 8 or images.shape[3] % 8:
            raise ConfigError(
                f"images must be (B, 3, H, W) with H, W divisible by 8, got {tuple(images.shape)}"
            )
        raw = self.encoder(images * 2 - 1)  # (B, C, H/8, W/8)
        return (raw - self.latent_shift.view(1, -1, 1, 1)) / self.latent_scale.view(1, -1, 1, 1)

    def decode(self, latents: torch.Tensor) -> torch.Tensor:
        raw = latents * self.latent_scale.view(1, -1, 1, 1) + self.latent_shift.view(1, -1, 1, 1)
        return (self.decoder(raw) + 1) / 2  # (B, 3, H, W)

    def set_latent_stats(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Standardize future encodings with these per-channel raw statistics (std floored)."""
        if mean.shape != (self.latent_channels,) or std.shape != (self.latent_channels,):
            raise ConfigError(
                f"latent stats must be ({self.latent_channels},), got {tuple(mean.shape)}, {tuple(std.shape)}"
            )
        self.latent_shift.copy_(mean)
        self.latent_scale.copy_(std.clamp(min=1e-3))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(images))


class LearnedTextEncoder(nn.Module):
    """Instruction text -> (B, L, D) embeddings and a mask; learned with the policy."""

    def __init__(self, dim: int = 128, max_len: int = 96, layers: int = 2, heads: int = 4):
        super().__init__()
        self.max_len = max_len
        self.embed = nn.Embedding(257, dim)  # bytes + padding (256)
        self.pos = nn.Parameter(torch.zeros(1, max_len, dim))
        layer = nn.TransformerEncoderLayer(
            dim, heads, 4 * dim, dropout=0.0, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)

    def tokenize(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        ids = torch.full((len(texts), self.max_len), 256, dtype=torch.long)
        for i, t in enumerate(texts):
            b = list(t.encode("utf-8"))[: self.max_len]
            ids[i, : len(b)] = torch.tensor(b, dtype=torch.long)
        return ids, ids != 256

    def forward(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """Each distinct text is encoded once and its rows gathered back: a batch of one task holds B
        copies of one instruction, and encoding every copy was a third of a tiny training step (the
        result and its gradient are the same, since the encoder treats each text alone)."""
        distinct = list(dict.fromkeys(texts))
        ids, mask = self.tokenize(distinct)
        ids, mask = ids.to(self.pos.device), mask.to(self.pos.device)
        x = self.embed(ids) + self.pos  # (U, L, D), U distinct texts
        # an empty text has no key to attend to: PyTorch's inference fast path (eval under no_grad) then
        # gives NaN. Its padding slot 0 is attended to inside the encoder; the mask returned stays empty,
        # so every reader still ignores the row
        attend = mask.clone()
        attend[:, 0] |= ~mask.any(1)
        encoded = self.encoder(x, src_key_padding_mask=~attend)  # (U, L, D)
        if len(distinct) == len(texts):
            return encoded, mask
        row = {t: i for i, t in enumerate(distinct)}
        index = torch.tensor([row[t] for t in texts], device=self.pos.device)
        return encoded[index], mask[index]  # (B, L, D), (B, L)
