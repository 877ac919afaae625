"""Exceptions of the retarget package (the root is :class:`robots.errors.LimaError`)."""

from __future__ import annotations

from robots.errors import LimaError

__all__ = ["ChainError", "OperatorFrameError", "ProfileError"]


class ChainError(LimaError, ValueError):
    """A frame whose path to the root holds a joint the compiled kinematics cannot represent."""


class ProfileError(LimaError, ValueError):
    """A calibration profile that is missing, of the wrong version, or has a malformed field."""


class OperatorFrameError(LimaError, ValueError):
    """An operator frame whose arrays have the wrong shape or whose side is unknown."""
