"""How the command-line entry points end on an error: the message, without a traceback, and exit code 2.

Every error the toolkit raises on purpose is a :class:`~robots.errors.LimaError`; an ``OSError`` (a
missing or existing file, a refused port) is the machine's answer to what the user asked for. Anything
else is a bug and keeps its traceback. Ctrl-C (SIGINT) ends a command with ``interrupted`` and exit code
130, as a shell reports it: what was finished stays (a recording keeps its finished episodes and
discards the one in progress).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from robots.errors import LimaError

__all__ = ["run_command"]


def run_command(command: Callable[..., int], *args) -> int:
    """``command(*args)``'s exit code, or 2 with ``error: <message>`` on stderr (130 when interrupted)."""
    try:
        return command(*args)
    except (LimaError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
