"""The latent regression head (:class:`~lima.configuration_regression.RegressionConfig`).

views (3 cameras, each (B, 16, h, w) frozen-tokenizer latents) --stack--> (B, 48, h, w)
  view_features "flatten": --conv 3x3, conv 3x3 /2, conv 3x3 /2--> (B, 4 W, h/4, w/4)
      --flatten, linear--> (B, hidden)
  view_features "keypoints": per camera --conv 3x3, conv 3x3, conv 1x1--> (B, P, h, w)
      --spatial soft-argmax--> (B, 2 P) for each camera --concat, linear--> (B, hidden)
state (B, 56) normalized [with ``velocity_input``: and the joint velocities (B, 56), concatenated]
  --MLP--> (B, state_width) (zeros with ``state_input`` off)
with ``object_aux``: (B, hidden) --linear--> (B, 3 n) the objects' normalized positions, trained against
the recorded ones, --linear--> (B, state_width) into the MLP beside the others (``objects_only``: instead
of the view features; ``object_teacher``: in training the recorded positions with noise go in its place)
with ``objective = "flow_matching"``: the noisy chunk x_t (B, K x M) --linear--> (B, hidden), plus the
embedding of its time t, beside the others; the MLP then predicts the clean chunk x0 from it
[all] --MLP--> (B, K x M): a chunk of the M joints that move in the data, normalized deltas to the
current state; joints that never moved are held (their normalized output is 0).

Flow matching (after Lipman et al. 2023, with x0 prediction as LiMA's Dreamer): x_t = (1 - t) x0 + t eps,
eps ~ N(0, I), t ~ U(0, 1), loss the MSE of the predicted x0. Sampling starts from a fresh eps and steps
t down a uniform grid, x_s = x0_hat + (s / t)(x_t - x0_hat), which stays on the straight path through
the current prediction; every call draws a new eps, so two calls may commit to different chunks where
the demonstrations differ.
"""

from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F
from torch import nn

from lima.augment import random_latent_shift
from lima.batching import CONSTANT_STD
from lima.configuration_regression import RegressionConfig
from lima.dit import TimestepEmbedder
from lima.held_objects import merge_placed
from lima.object_targets import taught_objects
from lima.spatial_softmax import SpatialSoftmax
from lima.tokenizers import ConvAutoencoder
from robots.errors import ConfigError

__all__ = ["LatentRegressionModel"]


class _Normalizer:
    """The chunk's normalization, as :class:`~lima.processor_lima.LimaProcessor` gives LiMA's."""

    def __init__(self, mean, std):
        self.action_mean = torch.as_tensor(mean, dtype=torch.float32)
        self.action_std = torch.as_tensor(std, dtype=torch.float32)

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.action_std.to(x.device) + self.action_mean.to(x.device)


class LatentRegressionModel(nn.Module):
    def __init__(self, config: RegressionConfig, action_mean, action_std, cameras: int = 3):
        super().__init__()
        self.config = c = config
        self.processor = _Normalizer(action_mean, action_std)
        self.tokenizer = ConvAutoencoder(c.latent_channels)
        moving = torch.as_tensor(action_std) > 10 * CONSTANT_STD  # joints the demonstrations moved
        self.register_buffer("moving", moving.clone(), persistent=False)
        self.m = int(moving.sum())
        w, hw = c.conv_width, c.latent_hw
        if c.view_features == "keypoints":
            # one stack per camera (grouped convolutions): a keypoint is a place in one camera's image
            n, p = cameras, c.keypoints
            self.conv = nn.Sequential(
                nn.Conv2d(n * c.latent_channels, n * w, 3, 1, 1, groups=n), nn.GELU(),
                nn.Conv2d(n * w, n * w, 3, 1, 1, groups=n), nn.GELU(),
                nn.Conv2d(n * w, n * p, 1, groups=n), SpatialSoftmax(hw, hw),
            )  # fmt: skip
            self.view_proj = nn.Linear(2 * n * p, c.hidden)
        else:
            self.conv = nn.Sequential(
                nn.Conv2d(cameras * c.latent_channels, w, 3, 1, 1), nn.GELU(),
                nn.Conv2d(w, 2 * w, 3, 2, 1), nn.GELU(),
                nn.Conv2d(2 * w, 2 * w, 3, 2, 1), nn.GELU(),
            )  # fmt: skip
            self.view_proj = nn.Linear(2 * w * (hw // 4) ** 2, c.hidden)
        # q, then qd with velocity_input, then with velocity_dropout the flag that qd is given
        state_dim = c.action_dim * (2 if c.velocity_input else 1) + (1 if c.velocity_dropout else 0)
        self.state = nn.Sequential(nn.Linear(state_dim, c.state_width), nn.GELU())
        width = (0 if c.objects_only else c.hidden) + c.state_width
        if c.object_dims:
            self.object_readout = nn.Linear(c.hidden, c.object_dims)
            self.object_embed = nn.Sequential(nn.Linear(c.object_dims, c.state_width), nn.GELU())
            # the objects' position statistics (metres), set from the data by the trainer
            self.register_buffer("object_mean", torch.zeros(c.object_dims))
            self.register_buffer("object_std", torch.ones(c.object_dims))
            width += c.state_width
        if c.objective == "flow_matching":
            self.noisy_chunk = nn.Linear(c.chunk * max(self.m, 1), c.hidden)
            self.time = TimestepEmbedder(c.hidden)
            width += c.hidden
        self.head = nn.Sequential(
            nn.GELU(), nn.Linear(width, c.hidden), nn.GELU(),
            nn.Linear(c.hidden, c.hidden), nn.GELU(), nn.Linear(c.hidden, c.chunk * max(self.m, 1)),
        )  # fmt: skip
        self.cameras = cameras

    def encode(self, images: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {cam: self.tokenizer.encode(img) for cam, img in images.items()}

    def set_object_stats(self, mean, std) -> None:
        """The recorded object positions' mean and std (metres), which the read-out is normalized by."""
        self.object_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.object_std.copy_(torch.as_tensor(std, dtype=torch.float32).clamp(min=1e-3))

    def predict(
        self,
        views: dict[str, torch.Tensor] | None,
        state: torch.Tensor,
        generator: torch.Generator | None = None,
        velocity: torch.Tensor | None = None,
        objects: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, K, 56) normalized chunk from the views' latents (camera order as given), the state and,
        with ``velocity_input``, the normalized joint velocities; with flow matching one sample, drawn
        with ``generator``. ``objects`` (B, object_dims) in metres, the read-out's layout, replaces what
        the read-out places wherever it is not NaN (:mod:`lima.held_objects`; handing the head the
        simulator's positions measures how much of its error is perception). ``views`` may be None where
        they cannot change the chunk (:meth:`sees_no_views`)."""
        cond, _ = self._condition(views, state, velocity, objects=objects)
        if self.config.objective == "l1":
            return self._chunk(self.head(cond))
        b, n = state.shape[0], self.config.chunk * max(self.m, 1)
        x = torch.randn((b, n), generator=generator, device=state.device)
        times = torch.linspace(1.0, 0.0, self.config.sampling_steps + 1).tolist()
        for t, s in itertools.pairwise(times):
            x0 = self._denoise(cond, x, torch.full((b,), t, device=state.device))
            x = x0 + (s / t) * (x - x0)  # at s = 0: x0
        return self._chunk(x)

    def predict_objects(
        self, views: dict[str, torch.Tensor], state: torch.Tensor, velocity: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, 3 n) the objects' positions read from the views, metres (world frame)."""
        if not self.config.object_dims:
            raise ConfigError("this head has no object read-out (trained with object_aux = 0)")
        return self._condition(views, state, velocity)[1] * self.object_std + self.object_mean

    def _condition(
        self, views, state, velocity=None, generator=None, objects=None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(the MLP's input from the views, state and read-out (B, width), the read-out or None);
        ``objects`` (metres) given, the MLP gets them in place of the read-out where not NaN."""
        if views is None:  # only where nothing the MLP reads comes from the views
            if not self.sees_no_views(objects):
                raise ConfigError(
                    "no views given: only a head with objects_only, handed every object's position, "
                    "acts without them"
                )
        elif len(views) != self.cameras:
            raise ConfigError(f"the head was built for {self.cameras} cameras, got {sorted(views)}")
        if self.config.velocity_input:
            if velocity is None:
                raise ConfigError("this head takes the joint velocities (velocity_input); none given")
            parts = [state, velocity]  # (B, 56) each
            if self.config.velocity_dropout:
                given = torch.ones(state.shape[0], 1, device=state.device)
                if self.training:
                    u = torch.rand(state.shape[0], 1, generator=generator, device=state.device)
                    given = (u >= self.config.velocity_dropout).to(state.dtype)
                parts = [state, velocity * given, given]
            state = torch.cat(parts, dim=-1)  # (B, 112) or (B, 113)
        parts = [self.state(state if self.config.state_input else torch.zeros_like(state))]
        read = None
        if views is None:  # objects_only, every object given: the MLP reads only the state and them
            given = (objects.to(state.dtype) - self.object_mean) / self.object_std
            parts.append(self.object_embed(given))
            return torch.cat(parts, dim=-1), read
        x = torch.cat(list(views.values()), dim=1)  # (B, 3 C, h, w)
        f = self.view_proj(self.conv(x).flatten(1))  # (B, 4 W h w / 16) or (B, 2 P cams) -> (B, hidden)
        if not self.config.objects_only:
            parts.insert(0, f)
        if self.config.object_dims:
            read = self.object_readout(f)  # (B, 3 n) normalized
            parts.append(self.object_embed(merge_placed(read, objects, self.object_mean, self.object_std)))
        elif objects is not None:
            raise ConfigError("objects were given to a head without an object read-out (object_aux = 0)")
        return torch.cat(parts, dim=-1), read

    def sees_no_views(self, objects: torch.Tensor | None) -> bool:
        """Whether the chunk is the same whatever the views are: a head that sees the views only
        through its object read-out (``objects_only``), handed every object's position (no NaN)."""
        return bool(
            self.config.objects_only and self.config.object_dims and objects is not None
            and not torch.isnan(objects).any()
        )  # fmt: skip

    def _denoise(self, cond: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The clean chunk (B, K M) predicted from the noisy one at time t (B,)."""
        noisy = self.noisy_chunk(x_t) + self.time(t)  # (B, hidden)
        return self.head(torch.cat([cond, noisy], dim=-1))  # (B, K M)

    def _chunk(self, out: torch.Tensor) -> torch.Tensor:
        """(B, K M) moving joints -> (B, K, 56), the joints that never moved held at 0."""
        b = out.shape[0]
        chunk = out.new_zeros(b, self.config.chunk, self.config.action_dim)
        chunk[:, :, self.moving] = out.reshape(b, self.config.chunk, -1)[..., : self.m]
        return chunk

    def losses(self, batch: dict, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        if "latents" not in batch:
            raise ConfigError("the regression head trains on cached latents (a frozen tokenizer)")
        views = batch["latents"]
        if self.config.latent_shift and self.training:
            views = random_latent_shift([views], self.config.latent_shift, generator)[0]
        teach = None
        if self.config.object_teacher and self.training:
            if "objects" not in batch:
                raise ConfigError("object_teacher needs the episodes' recorded object positions")
            teach = taught_objects(batch["objects"], self.config.object_teacher, generator)
        cond, objects = self._condition(views, batch["state"], batch.get("velocity"), generator, teach)
        target = batch["action"][..., self.moving]  # (B, K, M)
        pad = batch.get("action_is_pad")
        keep = torch.ones(target.shape[:2], device=target.device) if pad is None else (~pad).to(target.dtype)
        if self.config.objective == "l1":
            err = F.l1_loss(self._chunk(self.head(cond))[..., self.moving], target, reduction="none")
        else:  # noise_draws straight-path samples of each observation's chunk, one encoding for all
            n = self.config.noise_draws
            cond, target, keep = (v.repeat_interleave(n, dim=0) for v in (cond, target, keep))
            b = target.shape[0]
            t = torch.rand(b, generator=generator, device=target.device)
            eps = torch.randn(target.shape, generator=generator, device=target.device)
            tt = t.view(-1, 1, 1)
            x_t = ((1 - tt) * target + tt * eps).flatten(1)  # (B n, K M)
            x0 = self._denoise(cond, x_t, t).reshape(target.shape)  # (B n, K, M)
            err = (x0 - target).pow(2)
        err = err.mean(-1)  # (B, K)
        action_loss = (err * keep).sum() / keep.sum().clamp(min=1.0)
        zero = torch.zeros((), device=action_loss.device)
        out = {"loss": action_loss, "dream": zero, "refine": action_loss.detach(), "recon": zero}
        if objects is not None and self.config.object_aux > 0:
            if "objects" not in batch:
                raise ConfigError(
                    "object_aux needs the episodes' recorded object positions (batch 'objects')"
                )
            target = (batch["objects"] - self.object_mean) / self.object_std
            object_loss = F.l1_loss(objects, target)
            out["loss"] = action_loss + self.config.object_aux * object_loss
            out["objects"] = object_loss.detach()
        return out

    def forward(self, batch: dict, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        return self.losses(batch, generator)
