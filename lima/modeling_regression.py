"""The latent regression head (:class:`~lima.configuration_regression.RegressionConfig`).

views (3 cameras, each (B, 16, h, w) frozen-tokenizer latents) --stack--> (B, 48, h, w)
  --conv 3x3, conv 3x3 /2, conv 3x3 /2--> (B, 4 W, h/4, w/4) --flatten, linear--> (B, hidden)
state (B, 56) normalized --MLP--> (B, state_width)
[both] --MLP--> (B, K x M): a chunk of the M joints that move in the data, normalized deltas to the
current state; joints that never moved are held (their normalized output is 0).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from lima.augment import random_latent_shift
from lima.batching import CONSTANT_STD
from lima.configuration_regression import RegressionConfig
from lima.tokenizers import ConvAutoencoder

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
        self.conv = nn.Sequential(
            nn.Conv2d(cameras * c.latent_channels, w, 3, 1, 1), nn.GELU(),
            nn.Conv2d(w, 2 * w, 3, 2, 1), nn.GELU(),
            nn.Conv2d(2 * w, 2 * w, 3, 2, 1), nn.GELU(),
        )  # fmt: skip
        self.view_proj = nn.Linear(2 * w * (hw // 4) ** 2, c.hidden)
        self.state = nn.Sequential(nn.Linear(c.action_dim, c.state_width), nn.GELU())
        self.head = nn.Sequential(
            nn.GELU(), nn.Linear(c.hidden + c.state_width, c.hidden), nn.GELU(),
            nn.Linear(c.hidden, c.hidden), nn.GELU(), nn.Linear(c.hidden, c.chunk * max(self.m, 1)),
        )  # fmt: skip
        self.cameras = cameras

    def encode(self, images: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {cam: self.tokenizer.encode(img) for cam, img in images.items()}

    def predict(self, views: dict[str, torch.Tensor], state: torch.Tensor) -> torch.Tensor:
        """(B, K, 56) normalized chunk from the views' latents (camera order as given) and the state."""
        if len(views) != self.cameras:
            raise ValueError(f"the head was built for {self.cameras} cameras, got {sorted(views)}")
        x = torch.cat(list(views.values()), dim=1)  # (B, 3 C, h, w)
        f = self.view_proj(self.conv(x).flatten(1))  # (B, hidden)
        out = self.head(torch.cat([f, self.state(state)], dim=-1))  # (B, K M)
        b = state.shape[0]
        chunk = out.new_zeros(b, self.config.chunk, self.config.action_dim)
        chunk[:, :, self.moving] = out.reshape(b, self.config.chunk, -1)[..., : self.m]
        return chunk  # (B, K, 56)

    def losses(self, batch: dict, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        if "latents" not in batch:
            raise ValueError("the regression head trains on cached latents (a frozen tokenizer)")
        views = batch["latents"]
        if self.config.latent_shift and self.training:
            views = random_latent_shift([views], self.config.latent_shift, generator)[0]
        pred = self.predict(views, batch["state"])
        err = F.l1_loss(pred[..., self.moving], batch["action"][..., self.moving], reduction="none").mean(-1)
        pad = batch.get("action_is_pad")
        keep = torch.ones_like(err) if pad is None else (~pad).to(err.dtype)
        loss = (err * keep).sum() / keep.sum().clamp(min=1.0)
        zero = torch.zeros((), device=loss.device)
        return {"loss": loss, "dream": zero, "refine": loss.detach(), "recon": zero}

    def forward(self, batch: dict, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        return self.losses(batch, generator)
