"""The Future Dreamer: a DiT that denoises the future latents given the current views (slow system).

Input: the Dreamer-layout latent (B, C, 8, H, W) whose current-view slots (left_wrist, right_wrist,
primary) hold the clean observation latents and whose action and *_future slots hold the noisy state;
diffusion time t (B,); language embeddings (B, L, text_dim) with a mask. Language enters through
AdaLN (its masked mean, projected, added to the time embedding), visual tokens are the main stream.
Output: the x0 prediction of the whole latent (the current-view slots are replaced by the input's).
"""

from __future__ import annotations

import torch
from torch import nn

from lima.configuration_lima import LimaConfig
from lima.dit import AdaLNZeroBlock, FinalLayer, SlotPatchEmbed, TimestepEmbedder, init_dit_weights
from lima.latent_layout import DREAMER_SLOTS

CURRENT_VIEWS = ("left_wrist", "right_wrist", "primary")


class FutureDreamer(nn.Module):
    def __init__(self, config: LimaConfig):
        super().__init__()
        self.config = c = config
        d = c.dreamer_width
        self.embed = SlotPatchEmbed(
            c.latent_channels, len(DREAMER_SLOTS), c.latent_hw, c.latent_hw, c.patch, d
        )
        self.time = TimestepEmbedder(d)
        self.text = nn.Linear(c.text_dim, d)
        self.blocks = nn.ModuleList(
            AdaLNZeroBlock(d, c.dreamer_heads, c.mlp_ratio) for _ in range(c.dreamer_depth)
        )
        self.final = FinalLayer(d, c.latent_channels * c.patch**2)
        self.register_buffer(
            "_clean", torch.tensor([s in CURRENT_VIEWS for s in DREAMER_SLOTS]), persistent=False
        )
        if not any(p.is_meta for p in self.parameters()):
            init_dit_weights(self)

    def forward(
        self, z_t: torch.Tensor, t: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        mask = torch.ones(text.shape[:2], device=text.device) if text_mask is None else text_mask.float()
        pooled = (text * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1.0)  # (B, text_dim)
        cond = self.time(t) + self.text(pooled)  # (B, D)
        x = self.embed(z_t)  # (B, T, D)
        for block in self.blocks:
            x = block(x, cond)  # (B, T, D)
        x0 = self.embed.unpatchify(self.final(x, cond))  # (B, C, 8, H, W)
        keep = self._clean.view(1, 1, -1, 1, 1)
        return torch.where(keep, z_t, x0)  # the observed views are given, not predicted
