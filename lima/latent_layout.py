"""The latent tensor layout shared by the Future Dreamer and the Motion Refiner (paper, Appendix B).

Z has shape (B, C, N_slot, H, W): C = 16 latent channels, N_slot = 8 slots, H x W the latent grid
(28 x 28 at 224 px with 8x downsampling). Camera slots hold visual latents; action and state slots
hold flattened, normalized vectors *tiled* over C x H x W (the Cosmos-Policy convention) and are read
back by averaging the complete copies, so a round trip is exact and the model sees the values
everywhere in the slot.
"""

from __future__ import annotations

import torch

from lima.errors import LayoutError

DREAMER_SLOTS = (
    "blank", "left_wrist", "right_wrist", "primary", "action",
    "left_future", "right_future", "primary_future",
)  # fmt: skip
REFINER_SLOTS = (
    "blank", "left_wrist", "right_wrist", "primary", "arm_action", "left_hand_action", "right_hand_action",
    "primary_future",
)  # fmt: skip
# camera -> slot of its current view; the head camera is the paper's "primary" view
CAMERA_SLOTS = {"left_wrist": "left_wrist", "right_wrist": "right_wrist", "head": "primary"}


def copies(dim: int, slot_numel: int) -> int:
    """How many complete copies of a ``dim``-vector fit in a slot of ``slot_numel`` values."""
    if dim < 1 or dim > slot_numel:
        raise LayoutError(f"a {dim}-vector does not fit a slot of {slot_numel} values")
    return slot_numel // dim


def tile(values: torch.Tensor, c: int, h: int, w: int) -> torch.Tensor:
    """(B, D) -> (B, C, H, W): the vector repeated to fill the slot; the tail gets a partial copy."""
    if values.ndim != 2:
        raise LayoutError(f"values must be (B, D), got {tuple(values.shape)}")
    b, d = values.shape
    n = c * h * w
    k = copies(d, n)
    flat = values.repeat(1, k + 1)[:, :n]  # (B, (k+1) D) -> (B, C H W)
    return flat.reshape(b, c, h, w)


def untile(slot: torch.Tensor, dim: int) -> torch.Tensor:
    """(B, C, H, W) -> (B, D): the mean of the complete copies (the partial tail is ignored)."""
    if slot.ndim != 4:
        raise LayoutError(f"slot must be (B, C, H, W), got {tuple(slot.shape)}")
    b = slot.shape[0]
    n = slot[0].numel()
    k = copies(dim, n)
    c = slot.reshape(b, n)[:, : k * dim].reshape(b, k, dim)  # (B, k, D)
    first = c[:, 0]
    # the mean, written as first + mean of differences: exactly `first` when all copies agree
    return first + (c - first[:, None]).mean(dim=1)  # (B, D)


class LatentLayout:
    """Names the slots of a (B, C, N_slot, H, W) latent and reads/writes them."""

    def __init__(self, slots: tuple[str, ...], channels: int = 16, height: int = 28, width: int = 28):
        if len(set(slots)) != len(slots):
            raise LayoutError(f"slot names must be unique, got {slots}")
        self.slots, self.c, self.h, self.w = tuple(slots), channels, height, width
        self.index = {s: i for i, s in enumerate(self.slots)}

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(C, N_slot, H, W) of one sample."""
        return (self.c, len(self.slots), self.h, self.w)

    def empty(self, batch: int, **kw) -> torch.Tensor:
        return torch.zeros(batch, *self.shape, **kw)

    def check(self, z: torch.Tensor) -> None:
        if z.ndim != 5 or tuple(z.shape[1:]) != self.shape:
            raise LayoutError(
                f"latent must be (B, {self.c}, {len(self.slots)}, {self.h}, {self.w}), got {tuple(z.shape)}"
            )

    def slot(self, z: torch.Tensor, name: str) -> torch.Tensor:
        """A view (B, C, H, W) of one slot."""
        self.check(z)
        if name not in self.index:
            raise LayoutError(f"unknown slot {name!r}; slots are {self.slots}")
        return z[:, :, self.index[name]]

    def write(self, z: torch.Tensor, name: str, latent: torch.Tensor) -> None:
        """Put a (B, C, H, W) visual latent into a slot (in place)."""
        view = self.slot(z, name)
        if latent.shape != view.shape:
            raise LayoutError(f"slot {name!r} takes {tuple(view.shape)}, got {tuple(latent.shape)}")
        view.copy_(latent)

    def write_vector(self, z: torch.Tensor, name: str, values: torch.Tensor) -> None:
        """Tile a (B, D) vector into a slot (in place)."""
        self.write(z, name, tile(values, self.c, self.h, self.w))

    def read_vector(self, z: torch.Tensor, name: str, dim: int) -> torch.Tensor:
        return untile(self.slot(z, name), dim)


def _token_groups(steps: int, tokens: int) -> tuple[int, int]:
    """(steps per token, tokens per step) of a per-step slot: one of them is 1."""
    if steps % tokens == 0:
        return steps // tokens, 1
    if tokens % steps == 0:
        return 1, tokens // steps
    raise LayoutError(f"{steps} steps and {tokens} tokens per slot do not divide one another")


def write_steps(values: torch.Tensor, c: int, h: int, w: int, patch: int) -> torch.Tensor:
    """(B, K, D) per-step values -> (B, C, H, W) slot whose patch token j holds steps [g j, g j + g)
    (g = K / tokens; with more tokens than steps each step fills tokens / K consecutive tokens), the
    token's values tiled over its C x patch x patch entries in the order the DiT patchifies them."""
    if values.ndim != 3:
        raise LayoutError(f"values must be (B, K, D), got {tuple(values.shape)}")
    b, k, d = values.shape
    hp, wp = h // patch, w // patch
    g, r = _token_groups(k, hp * wp)
    tokens = values.reshape(b, k // g, g * d).repeat_interleave(r, dim=1)  # (B, T, g D)
    n = c * patch * patch
    flat = tile(tokens.reshape(b * hp * wp, g * d), n, 1, 1).reshape(b, hp, wp, c, patch, patch)
    return flat.permute(0, 3, 1, 4, 2, 5).reshape(b, c, h, w)  # (B, C, H, W)


def read_steps(slot: torch.Tensor, steps: int, dim: int, patch: int) -> torch.Tensor:
    """(B, C, H, W) -> (B, K, D), the inverse of :func:`write_steps` (the mean of each token's copies,
    and of the tokens of one step)."""
    if slot.ndim != 4:
        raise LayoutError(f"slot must be (B, C, H, W), got {tuple(slot.shape)}")
    b, c, h, w = slot.shape
    hp, wp = h // patch, w // patch
    g, r = _token_groups(steps, hp * wp)
    tokens = slot.reshape(b, c, hp, patch, wp, patch).permute(0, 2, 4, 1, 3, 5)  # (B, hp, wp, C, p, p)
    per_token = untile(tokens.reshape(b * hp * wp, c * patch * patch, 1, 1), g * dim)  # (B T, g D)
    return per_token.reshape(b, steps // g, r, g, dim).mean(dim=2).reshape(b, steps, dim)  # (B, K, D)
