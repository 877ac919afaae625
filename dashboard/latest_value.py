"""A latest-value handoff between a producer that must never wait and a consumer that may lag.

The control loop publishes every tick; the dashboard thread reads whatever is newest when it gets
round to it. Older values are overwritten, never queued, so a slow browser or a busy dashboard
thread cannot build a backlog that delays the loop: ``publish`` holds a lock only for a pointer swap.
"""

from __future__ import annotations

import threading


class LatestValue[T]:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value: T | None = None
        self._version = 0
        self._taken_version = 0
        self.overwritten = 0  # values replaced before anyone read them (the consumer was slower)

    def publish(self, value: T) -> None:
        with self._lock:
            if self._version > self._taken_version:
                self.overwritten += 1
            self._value = value
            self._version += 1

    def take(self, after: int = 0) -> tuple[int, T | None]:
        """The newest value and its version, or ``(after, None)`` when nothing newer than ``after``."""
        with self._lock:
            if self._version <= after:
                return after, None
            self._taken_version = self._version
            return self._version, self._value

    @property
    def version(self) -> int:
        return self._version
