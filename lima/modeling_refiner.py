"""The Motion Refiner: a smaller DiT that turns the intent into the executed chunk (fast system).

Input: the Refiner-layout bridge state (B, C, 8, H, W) — current-view slots hold the online
observation latents, the action slots (arm, left hand, right hand) and primary_future hold the bridge
state —, bridge time t (B,), the Dreamer's intent latent Z_int (Dreamer layout), and the robot state
(B, 56). Conditioning is decoupled (paper, Sec. 3.2):
- per camera slot, the online visual tokens are modulated by gamma/beta predicted token-wise from the
  matching imagined view of Z_int (eq. 2): T_mod = (1 + gamma(F)) * LayerNorm(T) + beta(F), zero-init
  so training starts from LayerNorm(T);
- the state is projected and added to the AdaLN condition of every block;
- with ``refiner_prior="gaussian_crossattn"`` (ablation) Z_int enters through cross-attention instead.
Output: the x0 prediction of the Refiner-layout latent.
"""

from __future__ import annotations

import torch
from torch import nn

from lima.configuration_lima import LimaConfig
from lima.dit import AdaLNZeroBlock, FinalLayer, SlotPatchEmbed, TimestepEmbedder, init_dit_weights
from lima.latent_layout import DREAMER_SLOTS, REFINER_SLOTS

# refiner camera slot -> the Dreamer slot holding its imagined future view
FUTURE_OF = {"left_wrist": "left_future", "right_wrist": "right_future", "primary": "primary_future"}


class MotionRefiner(nn.Module):
    def __init__(self, config: LimaConfig):
        super().__init__()
        self.config = c = config
        d, hw = c.refiner_width, c.latent_hw
        self.embed = SlotPatchEmbed(c.latent_channels, len(REFINER_SLOTS), hw, hw, c.patch, d)
        self.time = TimestepEmbedder(d)
        state_dim = c.action_dim * (2 if c.velocity_input else 1)  # q, and qd with velocity_input
        self.state = nn.Sequential(nn.Linear(state_dim, d), nn.SiLU(), nn.Linear(d, d))
        per_slot = self.embed.per_slot
        self._cam_tokens = {
            s: slice(REFINER_SLOTS.index(s) * per_slot, (REFINER_SLOTS.index(s) + 1) * per_slot)
            for s in FUTURE_OF
        }
        self._future_slot = {s: DREAMER_SLOTS.index(f) for s, f in FUTURE_OF.items()}
        if c.adaptive_modulation and c.future_visual_intent:
            self.future_embed = nn.Linear(c.latent_channels * c.patch**2, d)
            self.fusion_norm = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
            self.fusion = nn.Linear(d, 2 * d)  # token-wise gamma, beta from the imagined view
        if c.refiner_prior == "gaussian_crossattn":
            self.intent_embed = SlotPatchEmbed(c.latent_channels, len(DREAMER_SLOTS), hw, hw, c.patch, d)
            self.cross = nn.MultiheadAttention(d, c.refiner_heads, batch_first=True)
            self.cross_norm = nn.LayerNorm(d, eps=1e-6)
        self.blocks = nn.ModuleList(
            AdaLNZeroBlock(d, c.refiner_heads, c.mlp_ratio) for _ in range(c.refiner_depth)
        )
        self.final = FinalLayer(d, c.latent_channels * c.patch**2)
        if not any(p.is_meta for p in self.parameters()):
            init_dit_weights(self)
            if hasattr(self, "fusion"):
                nn.init.zeros_(self.fusion.weight)
                nn.init.zeros_(self.fusion.bias)

    def forward(
        self, z_t: torch.Tensor, t: torch.Tensor, z_int: torch.Tensor, state: torch.Tensor
    ) -> torch.Tensor:
        cond = self.time(t) + self.state(state)  # (B, D)
        x = self.embed(z_t)  # (B, T, D)
        if hasattr(self, "fusion"):
            parts = []
            for slot, tokens in self._cam_tokens.items():
                future = z_int[:, :, self._future_slot[slot] : self._future_slot[slot] + 1]  # (B, C, 1, H, W)
                f = self.future_embed(self.embed.patchify(future))  # (B, T_slot, D)
                gamma, beta = self.fusion(f).chunk(2, dim=-1)
                parts.append((tokens, (1 + gamma) * self.fusion_norm(x[:, tokens]) + beta))
            x = x.clone()
            for tokens, mod in parts:
                x[:, tokens] = mod
        if hasattr(self, "cross"):
            memory = self.intent_embed(z_int)  # (B, T_int, D)
            x = x + self.cross(self.cross_norm(x), memory, memory, need_weights=False)[0]
        for block in self.blocks:
            x = block(x, cond)
        return self.embed.unpatchify(self.final(x, cond))  # (B, C, 8, H, W)
