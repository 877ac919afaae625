"""Exceptions of the recorder package (the root is :class:`robots.errors.LimaError`)."""

from __future__ import annotations

from robots.errors import LimaError

__all__ = [
    "EpisodeFormatError",
    "EpisodeNotFoundError",
    "RecorderError",
]


class RecorderError(LimaError, RuntimeError):
    """Recording could not continue (disk full, I/O error); the message says which file and why."""


class EpisodeFormatError(LimaError, ValueError):
    """An episode file that is missing, truncated, corrupt or not of this schema; names file and field."""


class EpisodeNotFoundError(LimaError, FileNotFoundError):
    """A folder or file that holds no finished episodes."""
