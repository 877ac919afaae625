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
from lima.latent_layout import (
    CAMERA_SLOTS,
    DREAMER_SLOTS,
    REFINER_SLOTS,
    LatentLayout,
    read_steps,
    write_steps,
)
from robots.errors import ConfigError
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
    def _write_steps(self, layout: LatentLayout, z: torch.Tensor, slot: str, values: torch.Tensor) -> None:
        """(B, K, D) values into a slot: tiled flat (paper) or a token per step (``action_layout``)."""
        if self.config.action_layout == "per_step":
            layout.write(z, slot, write_steps(values, layout.c, layout.h, layout.w, self.config.patch))
        else:
            layout.write_vector(z, slot, values.reshape(values.shape[0], -1))

    def _read_steps(self, layout: LatentLayout, z: torch.Tensor, slot: str, steps: int, dim: int):
        if self.config.action_layout == "per_step":
            return read_steps(layout.slot(z, slot), steps, dim, self.config.patch)
        return layout.read_vector(z, slot, steps * dim).reshape(z.shape[0], steps, dim)

    def write_coarse(self, z_dream: torch.Tensor, coarse: torch.Tensor) -> None:
        """Put a (B, coarse_steps, 56) coarse action prior into a Dreamer-layout latent (in place)."""
        self._write_steps(self.dream, z_dream, "action", coarse)

    def read_coarse(self, z_dream: torch.Tensor) -> torch.Tensor:
        """(B, coarse_steps, 56) normalized coarse action prior from a Dreamer-layout latent."""
        c = self.config
        return self._read_steps(self.dream, z_dream, "action", c.coarse_steps, c.action_dim)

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
                raise ConfigError("LimaConfig.dreamer_state is on: the Dreamer needs the (B, 56) state")
            if state_norm.ndim != 2 or state_norm.shape != (ref.shape[0], self.config.action_dim):
                raise ConfigError(
                    f"state must be (B, {self.config.action_dim}) for B = {ref.shape[0]}, "
                    f"got {tuple(state_norm.shape)}"
                )
            self.dream.write_vector(z, "blank", state_norm.to(z.dtype))
        return z

    def dreamer_target(
        self, views, futures, chunk_norm: torch.Tensor, state_norm: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, C, 8, H, W); ``chunk_norm`` is (B, K, 56) normalized, ``state_norm`` (B, 56)."""
        z = self.dreamer_condition(views, state_norm)
        self.write_coarse(z, chunk_norm[:, :: self.stride])  # (B, coarse_steps, 56)
        if self.config.future_visual_intent:
            for cam, lat in futures.items():
                self.dream.write(z, FUTURE_SLOT[cam], lat)
        return z

    def refiner_target(self, views, futures, chunk_norm: torch.Tensor) -> torch.Tensor:
        b = chunk_norm.shape[0]
        z = self.refine.empty(b, device=chunk_norm.device)
        self._views(self.refine, z, views)
        self.write_chunk(z, chunk_norm)
        if "head" in futures:
            self.refine.write(z, "primary_future", futures["head"])
        return z

    def write_chunk(self, z: torch.Tensor, chunk_norm: torch.Tensor) -> None:
        """Put a (B, K, 56) normalized chunk into a Refiner-layout latent's action slots (in place)."""
        if self.config.multi_action_tokens:
            for slot, part in PARTS.items():
                self._write_steps(self.refine, z, slot, chunk_norm[:, :, part])
        else:
            self._write_steps(self.refine, z, "arm_action", chunk_norm)

    def bridge_prior(
        self,
        z_int: torch.Tensor,
        views,
        lag: torch.Tensor | None = None,
        offset: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """X1 in the Refiner layout from the Dreamer's intent latent; ``lag`` (B,) is the intent's age in
        control steps, by which its coarse prior is moved on (:func:`lima.intent_lag.shift_prior`).
        ``offset`` (B, 56), for relative actions: (intent's state - current state) / action std, which
        re-refers a prior made relative to the intent's older state to the current one."""
        c, b = self.config, z_int.shape[0]
        coarse = self.read_coarse(z_int)  # (B, coarse_steps, 56)
        replicated = coarse.repeat_interleave(
            self.stride, dim=1
        )  # (B, K, 56): the coarse prior along the horizon
        replicated = shift_prior(replicated, lag)  # (B, K, 56), step k at the chunk's instant k
        if offset is not None:
            replicated = replicated + offset.to(replicated.dtype)[:, None, :]
        x1 = self.refine.empty(b, device=z_int.device, dtype=z_int.dtype)
        self._views(self.refine, x1, views)
        self.write_chunk(x1, replicated)
        if c.future_visual_intent:
            self.refine.write(x1, "primary_future", self.dream.slot(z_int, "primary_future"))
        return x1

    def dreamer_action_mask(self, keep: torch.Tensor) -> dict[str, torch.Tensor]:
        """Loss weights of the Dreamer's action slot from a (B, K, 56) 0/1 mask of the chunk's steps."""
        z = self.dream.empty(keep.shape[0], device=keep.device, dtype=keep.dtype)
        self._write_steps(self.dream, z, "action", keep[:, :: self.stride])
        return {"action": self.dream.slot(z, "action")}

    def refiner_action_mask(self, keep: torch.Tensor) -> dict[str, torch.Tensor]:
        """Loss weights of the Refiner's action slots from a (B, K, 56) 0/1 mask of the chunk's steps."""
        z = self.refine.empty(keep.shape[0], device=keep.device, dtype=keep.dtype)
        self.write_chunk(z, keep)
        slots = PARTS if self.config.multi_action_tokens else {"arm_action": None}
        return {s: self.refine.slot(z, s) for s in slots}

    def read_chunk(self, z: torch.Tensor) -> torch.Tensor:
        """(B, K, 56) normalized chunk from a Refiner-layout latent."""
        c = self.config
        if not c.multi_action_tokens:
            return self._read_steps(self.refine, z, "arm_action", c.chunk, c.action_dim)
        parts = [
            self._read_steps(self.refine, z, slot, c.chunk, p.stop - p.start) for slot, p in PARTS.items()
        ]
        return torch.cat(parts, dim=-1)  # (B, K, 56): arms 0:12, left hand 12:34, right hand 34:56
