"""Domain exceptions of the robots package: each says what was wrong, with the offending value."""

from __future__ import annotations


class DescriptionError(ValueError):
    """A robot description (URDF, official model path, rig layout) is missing or malformed."""


class CommandError(ValueError):
    """A rig command is malformed: wrong shape, non-finite values, or an unknown joint."""


class UnknownTaskError(KeyError):
    """A task name that is not registered."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else "unknown task"
