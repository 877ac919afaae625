"""Exceptions of the teleop package (the root is :class:`robots.errors.LimaError`)."""

from __future__ import annotations

from robots.errors import LimaError

__all__ = [
    "GloveProtocolError",
    "LinkKeyError",
    "StationError",
    "StreamFormatError",
    "TrackerLibraryMissingError",
]


class TrackerLibraryMissingError(LimaError, ImportError):
    """The tracking library a source needs is not installed."""


class LinkKeyError(LimaError, ValueError):
    """A signing key file that is missing, unreadable or not 32 bytes."""


class GloveProtocolError(LimaError, ValueError):
    """A datagram that is not a valid glove sample (wrong size, magic, side or values)."""


class StreamFormatError(LimaError, ValueError):
    """A malformed operator stream file; the message names the file, line and field."""


class StationError(LimaError, RuntimeError):
    """The station cannot go on: no terminal for the session keys, the retarget worker failed, the
    link's MAVLink dialect could not be generated."""
