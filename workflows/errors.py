"""Exceptions of the application layer (the root is :class:`robots.errors.LimaError`)."""

from __future__ import annotations

from robots.errors import LimaError

__all__ = ["HarnessError", "InputNotFoundError"]


class InputNotFoundError(LimaError, FileNotFoundError):
    """A folder a command needs that holds nothing of what it should (trial logs, a LeRobot dataset or
    model)."""


class HarnessError(LimaError, RuntimeError):
    """A harness step that failed: a baseline's training saved no checkpoint, a video writer would not
    open."""
