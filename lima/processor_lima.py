"""Assembling LiMA's latents from data, and reading action chunks back out.

Dreamer layout (targets): current views in left_wrist / right_wrist / primary, the normalized state
tiled into ``blank`` (given, like the views; ``LimaConfig.dreamer_state``), the coarse action prior
(every K/coarse_steps-th step of the normalized chunk) tiled into ``action``, the future views in the
``*_future`` slots. Refiner layout (X0): current views, the chunk's arm / left-hand / right-hand parts
tiled into their slots (or the whole chunk in ``arm_action`` without multi-action tokens), the primary
future view. The bridge prior X1 is built from the Dreamer's intent: its coarse action replicated along
the horizon into the action slots, its imagined primary future view, and the current views.
"""

from __future__ import annotations

import numpy as np
import torch

from lima.configuration_lima import LimaConfig
from lima.intent_lag import shift_prior
from lima.latent_layout import CAMERA_SLOTS, DREAMER_SLOTS, REFINER_SLOTS, LatentLayout
from robots.layout import ARMS, LEFT_HAND, RIGHT_HAND

PARTS = {"arm_action": ARMS, "left_hand_action": LEFT_HAND, "right_hand_action": RIGHT_HAND}
FUTURE_SLOT = {"left_wrist": "left_future", "right_wrist": "right_future", "head": "primary_future"}


class LimaProcessor:
    def __init__(self, config: LimaConfig, action_mean: np.ndarray, action_std: np.ndarray):
        self.config = c = config
        self.dream = LatentLayout(DREAMER_SLOTS, c.latent_channels, c.latent_hw, c.latent_hw)
        self.refine = LatentLayout(REFINER_SLOTS, c.latent_channels, c.latent_hw, c.latent_hw)
        self.action_mean = torch.as_tensor(action_mean, dtype=torch.float32)
        self.action_std = torch.as_tensor(action_std, dtype=torch.float32)
        self.stride = c.chunk // c.coarse_steps

    # --- normalization ---------------------------------------------------------------------------
    def normalize(self, actions: torch.Tensor) -> torch.Tensor:
        return (actions - self.action_mean.to(actions.device)) / self.action_std.to(actions.device)

    def unnormalize(self, actions: torch.Tensor) -> torch.Tensor:
        return actions * self.action_std.to(actions.device) + self.action_mean.to(actions.device)

    # --- layouts ---------------------------------------------------------------------------------
    def _views(self, layout: LatentLayout, z: torch.Tensor, views: dict[str, torch.Tensor]) -> None:
        for cam, lat in views.items():
            layout.write(z, CAMERA_SLOTS[cam], lat)

    def dreamer_condition(self, views, state_norm: torch.Tensor | None) -> torch.Tensor:
        """The Dreamer's given slots: current views, and the state tiled into ``blank`` (zeros elsewhere)."""
        ref = next(iter(views.values()))
        z = self.dream.empty(ref.shape[0], device=ref.device, dtype=ref.dtype)
        self._views(self.dream, z, views)
        if self.config.dreamer_state:
            if state_norm is None:
                raise ValueError("LimaConfig.dreamer_state is on: the Dreamer needs the (B, 56) state")
            if state_norm.ndim != 2 or state_norm.shape != (ref.shape[0], self.config.action_dim):
                raise ValueError(
                    f"state must be (B, {self.config.action_dim}) for B = {ref.shape[0]}, "
                    f"got {tuple(state_norm.shape)}"
                )
            self.dream.write_vector(z, "blank", state_norm.to(z.dtype))
        return z

    def dreamer_target(
        self, views, futures, chunk_norm: torch.Tensor, state_norm: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, C, 8, H, W); ``chunk_norm`` is (B, K, 56) normalized, ``state_norm`` (B, 56)."""
        b = chunk_norm.shape[0]
        z = self.dreamer_condition(views, state_norm)
        coarse = chunk_norm[:, :: self.stride]  # (B, coarse_steps, 56)
        self.dream.write_vector(z, "action", coarse.reshape(b, -1))
        if self.config.future_visual_intent:
            for cam, lat in futures.items():
                self.dream.write(z, FUTURE_SLOT[cam], lat)
        return z

    def refiner_target(self, views, futures, chunk_norm: torch.Tensor) -> torch.Tensor:
        b = chunk_norm.shape[0]
        z = self.refine.empty(b, device=chunk_norm.device)
        self._views(self.refine, z, views)
        self._write_chunk(z, chunk_norm)
        if "head" in futures:
            self.refine.write(z, "primary_future", futures["head"])
        return z

    def _write_chunk(self, z: torch.Tensor, chunk_norm: torch.Tensor) -> None:
        b = chunk_norm.shape[0]
        if self.config.multi_action_tokens:
            for slot, part in PARTS.items():
                self.refine.write_vector(z, slot, chunk_norm[:, :, part].reshape(b, -1))
        else:
            self.refine.write_vector(z, "arm_action", chunk_norm.reshape(b, -1))

    def bridge_prior(self, z_int: torch.Tensor, views, lag: torch.Tensor | None = None) -> torch.Tensor:
        """X1 in the Refiner layout from the Dreamer's intent latent; ``lag`` (B,) is the intent's age in
        control steps, by which its coarse prior is moved on (:func:`lima.intent_lag.shift_prior`)."""
        c, b = self.config, z_int.shape[0]
        coarse = self.dream.read_vector(z_int, "action", c.coarse_steps * c.action_dim).reshape(
            b, c.coarse_steps, -1
        )
        replicated = coarse.repeat_interleave(
            self.stride, dim=1
        )  # (B, K, 56): the coarse prior along the horizon
        replicated = shift_prior(replicated, lag)  # (B, K, 56), step k at the chunk's instant k
        x1 = self.refine.empty(b, device=z_int.device, dtype=z_int.dtype)
        self._views(self.refine, x1, views)
        self._write_chunk(x1, replicated)
        if c.future_visual_intent:
            self.refine.write(x1, "primary_future", self.dream.slot(z_int, "primary_future"))
        return x1

    def read_chunk(self, z: torch.Tensor) -> torch.Tensor:
        """(B, K, 56) normalized chunk from a Refiner-layout latent."""
        c, b = self.config, z.shape[0]
        if not c.multi_action_tokens:
            return self.refine.read_vector(z, "arm_action", c.chunk * c.action_dim).reshape(
                b, c.chunk, c.action_dim
            )
        out = torch.empty(b, c.chunk, c.action_dim, device=z.device, dtype=z.dtype)
        for slot, part in PARTS.items():
            width = part.stop - part.start
            out[:, :, part] = self.refine.read_vector(z, slot, c.chunk * width).reshape(b, c.chunk, width)
        return out
