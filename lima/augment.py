"""Random shifts of cached view latents (DrQ's random-shift augmentation, on the latent grid).

A policy trained on a few dozen demonstrations sees each camera from exactly one place; shifting its
views by a few pixels teaches it to read positions relative to what is in the view rather than to
memorize absolute pixel positions. With a frozen tokenizer the views are latents (8 px a grid cell), so
the shift is whole cells, edge-replicated. A camera's current, future and intent views of one sample get
the same shift, so the relation between them (what the Dreamer learns to imagine) is kept.
"""

from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F

from robots.errors import ConfigError

__all__ = ["random_latent_shift"]


def random_latent_shift(
    groups: list[dict[str, torch.Tensor]], max_shift: int, generator: torch.Generator | None = None
) -> list[dict[str, torch.Tensor]]:
    """Each dict maps camera -> (B, C, h, w) latents; returns shifted copies. Per sample and camera an
    offset (dy, dx) in [-max_shift, max_shift]^2 is drawn and applied to that camera in every dict."""
    if max_shift < 0:
        raise ConfigError(f"max_shift must be >= 0, got {max_shift}")
    if max_shift == 0 or not groups:
        return groups
    cams = list(groups[0])
    out: list[dict[str, torch.Tensor]] = [dict(g) for g in groups]
    s = max_shift
    for cam in cams:
        ref = groups[0][cam]
        b, _, h, w = ref.shape
        dev = ref.device
        offsets = torch.randint(0, 2 * s + 1, (b, 2), generator=generator, device=dev)  # (B, 2) in [0, 2s]
        for g, shifted in zip(groups, out, strict=True):
            x = g[cam]
            padded = F.pad(x, (s, s, s, s), mode="replicate")  # (B, C, h + 2s, w + 2s)
            res = torch.empty_like(x)
            for dy, dx in itertools.product(range(2 * s + 1), repeat=2):
                pick = (offsets[:, 0] == dy) & (offsets[:, 1] == dx)
                if pick.any():
                    res[pick] = padded[pick, :, dy : dy + h, dx : dx + w]
            shifted[cam] = res
    return out
