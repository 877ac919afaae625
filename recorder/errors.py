"""Domain exceptions of the recorder."""

from __future__ import annotations


class RecorderError(RuntimeError):
    """Recording could not continue (disk full, I/O error); the message says which file and why."""


class EpisodeFormatError(ValueError):
    """An episode file that is missing, truncated, corrupt or not of this schema; names file and field."""
