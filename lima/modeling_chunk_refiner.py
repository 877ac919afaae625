"""The chunk Refiner: the Motion Refiner as a convolution over the latents and an MLP over the chunk
(``LimaConfig.refiner_arch = "chunk_mlp"``), in place of the DiT of :mod:`lima.modeling_refiner`.

Why it exists: on this 2-core CPU the DiT Refiner learned 10-20x less per minute than a plain
convolution + MLP head on the same frozen latents (issue 22; ``benchmarks/results/policy_quality.md``).
This keeps LiMA's decoupling (the Dreamer imagines, the Refiner bridges from its intent to the chunk)
and its interface: the same Refiner-layout input and output, the same bridge and losses, so the
trainer, the runtime and every ablation switch run it unchanged.

z_t's current views (3 slots) and Z_int's imagined future views (3 ``*_future`` slots, the visual
intent), stacked (B, 6 C, h, w) --conv 3x3, conv 3x3 /2, conv 3x3 /2, flatten, linear--> (B, hidden)
state (B, 56) --linear--> (B, state_width)
the bridge state's chunk, read from z_t's action slots, moving joints (B, K M) --linear-->, plus the
embedding of the bridge time t, (B, hidden)
[all] --MLP--> (B, K M) the x0 prediction of the chunk, written into the action slots; the view slots
are z_t's and ``primary_future`` is Z_int's imagined view (this Refiner does not re-imagine it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import nn

from lima.batching import CONSTANT_STD
from lima.configuration_lima import LimaConfig
from lima.dit import TimestepEmbedder
from lima.held_objects import merge_placed
from lima.latent_layout import DREAMER_SLOTS, REFINER_SLOTS
from robots.errors import ConfigError

__all__ = ["ChunkContext", "ChunkRefiner"]

_CURRENT = tuple(REFINER_SLOTS.index(s) for s in ("left_wrist", "right_wrist", "primary"))
_IMAGINED = tuple(DREAMER_SLOTS.index(s) for s in ("left_future", "right_future", "primary_future"))
_PRIMARY_FUTURE = REFINER_SLOTS.index("primary_future")


class ChunkContext(NamedTuple):
    """The prediction's inputs other than the noisy chunk and its time."""

    features: torch.Tensor  # (B, 2 hidden + state width [+ state width with objects])
    objects: torch.Tensor | None  # (B, 3 n) the normalized object read-out, or None without one


class ChunkRefiner(nn.Module):
    def __init__(self, config: LimaConfig, processor):
        """``processor`` (:class:`~lima.processor_lima.LimaProcessor`) reads and writes the chunk in the
        Refiner layout; its action std says which joints move in the data."""
        super().__init__()
        self.config = c = config
        self.processor = processor
        moving = processor.action_std > 10 * CONSTANT_STD
        self.register_buffer("moving", moving.clone(), persistent=False)
        self.m = max(int(moving.sum()), 1)
        w, hw, d = c.chunk_conv_width, c.latent_hw, c.chunk_hidden
        views = 2 * len(_CURRENT) if c.future_visual_intent else len(_CURRENT)
        self.conv = nn.Sequential(
            nn.Conv2d(views * c.latent_channels, w, 3, 1, 1), nn.GELU(),
            nn.Conv2d(w, 2 * w, 3, 2, 1), nn.GELU(),
            nn.Conv2d(2 * w, 2 * w, 3, 2, 1), nn.GELU(),
        )  # fmt: skip
        self.view_proj = nn.Linear(2 * w * (hw // 4) ** 2, d)
        self.state = nn.Linear(c.action_dim * (2 if c.velocity_input else 1), c.chunk_state_width)
        self.noisy_chunk = nn.Linear(c.chunk * self.m, d)
        self.time = TimestepEmbedder(d)
        width = 2 * d + c.chunk_state_width
        if c.object_dims:
            self.object_readout = nn.Linear(d, c.object_dims)
            self.object_embed = nn.Sequential(nn.Linear(c.object_dims, c.chunk_state_width), nn.GELU())
            # the read-out targets' mean and std (metres), set from the data by the trainer
            self.register_buffer("object_mean", torch.zeros(c.object_dims))
            self.register_buffer("object_std", torch.ones(c.object_dims))
            width += c.chunk_state_width
        self.head = nn.Sequential(
            nn.GELU(), nn.Linear(width, d), nn.GELU(),
            nn.Linear(d, d), nn.GELU(), nn.Linear(d, c.chunk * self.m),
        )  # fmt: skip

    def set_object_stats(self, mean, std) -> None:
        """The read-out targets' mean and std (metres), which the read-out is normalized by."""
        self.object_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.object_std.copy_(torch.as_tensor(std, dtype=torch.float32).clamp(min=1e-3))

    def forward(
        self,
        z_t: torch.Tensor,
        t: torch.Tensor,
        z_int: torch.Tensor,
        state: torch.Tensor,
        return_objects: bool = False,
        objects: torch.Tensor | None = None,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """The x0 prediction (Refiner layout); with ``return_objects`` also the object read-out (B, 3 n),
        normalized (a Refiner built with ``object_aux``). ``objects`` as for :meth:`context` (teacher
        forcing hands in the recorded positions)."""
        context = self.context(z_t, z_int, state, objects)
        x0 = self.predict(context, z_t, t, z_int)
        if return_objects:
            if context.objects is None:
                raise ConfigError("this Refiner has no object read-out (object_aux = 0)")
            return x0, context.objects
        return x0

    def context(
        self,
        z_given: torch.Tensor,
        z_int: torch.Tensor,
        state: torch.Tensor,
        objects: torch.Tensor | None = None,
    ) -> ChunkContext:
        """What the prediction reads besides the noisy chunk: the current views of ``z_given`` (a
        Refiner-layout latent whose view slots are the observation), Z_int's imagined views and the
        state. It is the same at every bridge step, so the sampler computes it once (:meth:`sampler`).
        ``objects`` (B, object_dims) metres replace the read-out's placing where not NaN
        (:mod:`lima.held_objects`); the context's ``objects`` stays the read-out's own."""
        views = [z_given[:, :, i] for i in _CURRENT]  # 3 x (B, C, h, w)
        if self.config.future_visual_intent:
            views += [z_int[:, :, i] for i in _IMAGINED]
        f = self.view_proj(self.conv(torch.cat(views, dim=1)).flatten(1))  # (B, 6 C, h, w) -> (B, hidden)
        parts = [f, self.state(state)]
        read = None
        if self.config.object_dims:
            read = self.object_readout(f)  # (B, 3 n) normalized
            parts.append(self.object_embed(merge_placed(read, objects, self.object_mean, self.object_std)))
        elif objects is not None:
            raise ConfigError("objects were given to a Refiner without an object read-out (object_aux = 0)")
        return ChunkContext(torch.cat(parts, dim=-1), read)

    def predict(self, context: ChunkContext, z_t: torch.Tensor, t: torch.Tensor, z_int: torch.Tensor):
        """The x0 prediction (Refiner layout) from z_t's noisy chunk at bridge time t (B,)."""
        b, k = z_t.shape[0], self.config.chunk
        chunk_t = self.processor.read_chunk(z_t)[..., self.moving].reshape(b, -1)  # (B, K M)
        noisy = self.noisy_chunk(chunk_t) + self.time(t)  # (B, hidden)
        out = self.head(torch.cat([context.features, noisy], dim=-1))  # (B, K M)
        chunk = out.new_zeros(b, k, self.config.action_dim)
        chunk[:, :, self.moving] = out.reshape(b, k, -1)[..., : int(self.moving.sum())]
        x0 = z_t.clone()
        self.processor.write_chunk(x0, chunk)  # (B, C, 8, H, W): the action slots
        x0[:, :, _PRIMARY_FUTURE] = z_int[:, :, DREAMER_SLOTS.index("primary_future")]
        return x0

    def sampler(
        self,
        z_given: torch.Tensor,
        z_int: torch.Tensor,
        state: torch.Tensor,
        objects: torch.Tensor | None = None,
    ) -> tuple[Callable[[torch.Tensor, torch.Tensor], torch.Tensor], torch.Tensor | None]:
        """(``(z_t, t) -> x0``, as :meth:`forward` with these inputs, for a sampler whose view slots and
        intent stay fixed over its steps; the read-out's placing, normalized, or None): the views'
        features are computed once, not at every step (a 10-step bridge at one observation: 85 against
        94 ms on this CPU). ``objects`` as for :meth:`context`."""
        context = self.context(z_given, z_int, state, objects)
        return (lambda z_t, t: self.predict(context, z_t, t, z_int)), context.objects
