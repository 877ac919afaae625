"""Exceptions of the lima package (the root is :class:`robots.errors.LimaError`)."""

from __future__ import annotations

from robots.errors import LimaError

__all__ = [
    "CheckpointMismatchError",
    "CheckpointNotFoundError",
    "LayoutError",
]


class CheckpointNotFoundError(LimaError, FileNotFoundError):
    """A run folder without the checkpoint it should hold (config.json, model.safetensors)."""


class CheckpointMismatchError(LimaError, RuntimeError):
    """Saved weights that do not fit the model their config describes (missing or unexpected keys)."""


class LayoutError(LimaError, ValueError):
    """A latent or a value tensor whose shape does not fit the layout."""
