"""Operator sources: live devices, a recorded stream, or a script — all through one path.

Every source writes into an :class:`~teleop.operator_state.OperatorState` (live drivers from their own
threads at native rates); the teleop loop reads ``latest()``. Sources without hardware can also run
*synchronously* on a virtual clock (``advance_to``), so a simulation that runs faster or slower than
real time still sees the operator at the right moments — the samples still go through the same state.
"""

from __future__ import annotations

import abc
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from retarget.operator_frame import SIDES, OperatorFrame
from robots.errors import ConfigError
from teleop.operator_state import OperatorState
from teleop.operator_stream import StreamSample, read_stream


class OperatorSource(abc.ABC):
    """Something that keeps an OperatorState up to date."""

    def __init__(self, state: OperatorState | None = None):
        self.state = state or OperatorState()

    @abc.abstractmethod
    def start(self) -> OperatorSource:
        """Begin producing samples on background threads."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop the threads and release devices. Safe to call twice."""

    def latest(self, t_ns: int | None = None) -> OperatorFrame:
        return self.state.snapshot(t_ns)

    def __enter__(self) -> OperatorSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class ThreadedSource(OperatorSource):
    """A source whose samples come from one background thread (``_run``), with open/close hooks."""

    def __init__(self, state: OperatorState | None = None):
        super().__init__(state)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> ThreadedSource:
        self._open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self._close()

    @property
    def running(self) -> bool:
        """Started and not stopped: a session that finds its source running leaves it running."""
        return self._thread is not None and self._thread.is_alive() and not self._stop.is_set()

    def _open(self) -> None:
        """Acquire devices (runs in start(), before the thread)."""

    def _close(self) -> None:
        """Release devices (runs in stop(), after the thread)."""

    @abc.abstractmethod
    def _run(self) -> None:
        """The thread body; return when ``self._stop`` is set."""


class _Clocked(ThreadedSource):
    """A source that can run on its own thread in real time or be advanced on a virtual clock."""

    def __init__(self, state: OperatorState | None = None):
        super().__init__(state)
        self.t0_ns: int | None = None
        self.done = threading.Event()

    def _open(self) -> None:
        self.t0_ns = time.monotonic_ns()

    def _run(self) -> None:
        assert self.t0_ns is not None
        while not self._stop.is_set() and not self.done.is_set():
            now = time.monotonic_ns()
            wait_ns = self._publish_until(now - self.t0_ns, self.t0_ns)
            self._stop.wait(min(max(wait_ns, 2e5), 5e6) * 1e-9)

    def advance_to(self, t_ns: int, t0_ns: int = 0) -> None:
        """Publish everything due by ``t_ns`` (virtual clock), stamped ``t0_ns + due time``."""
        self._publish_until(t_ns - t0_ns, t0_ns)

    @abc.abstractmethod
    def _publish_until(self, t_rel_ns: int, t0_ns: int) -> int:
        """Publish samples due by ``t_rel_ns``; return ns until the next one is due."""


class ReplayOperator(_Clocked):
    """Plays a recorded operator stream at its native timing (``speed`` scales time)."""

    def __init__(self, path: str | Path, state: OperatorState | None = None, speed: float = 1.0):
        super().__init__(state)
        if speed <= 0:
            raise ConfigError(f"speed must be > 0, got {speed}")
        self.header, self.samples = read_stream(path)
        self.speed = speed
        self._i = 0
        self._first = self.samples[0].t_ns if self.samples else 0

    @property
    def duration_s(self) -> float:
        return (self.samples[-1].t_ns - self._first) * 1e-9 / self.speed if self.samples else 0.0

    def _publish_until(self, t_rel_ns: int, t0_ns: int) -> int:
        while self._i < len(self.samples):
            s = self.samples[self._i]
            due = int((s.t_ns - self._first) / self.speed)
            if due > t_rel_ns:
                return due - t_rel_ns
            publish(self.state, s, t0_ns + due)
            self._i += 1
        self.done.set()
        return 10_000_000


def publish(state: OperatorState, s: StreamSample, t_ns: int) -> None:
    """Write one recorded sample into the state, as its live driver would."""
    if s.kind == "wrist":
        state.update_wrist(s.side, s.pose, s.valid, t_ns=t_ns)  # type: ignore[arg-type]
    elif s.kind == "glove":
        state.update_glove(s.side, np.deg2rad(s.angles_deg), s.valid, t_ns=t_ns)  # type: ignore[arg-type]
    elif s.kind == "clutch":
        state.set_engaged(bool(s.engaged), t_ns=t_ns)


WristFn = Callable[[str, float], np.ndarray | None]  # (side, t seconds) -> (7,) pose in tracking space
GloveFn = Callable[[str, float], np.ndarray | None]  # (side, t seconds) -> (20,) angles in degrees


class ScriptedOperator(_Clocked):
    """An operator whose wrists and fingers follow functions of time, sampled at device rates."""

    def __init__(
        self,
        wrist: WristFn,
        glove: GloveFn,
        state: OperatorState | None = None,
        tracker_hz: float = 120.0,
        glove_hz: float = 90.0,
        duration_s: float | None = None,
    ):
        super().__init__(state)
        if tracker_hz <= 0 or glove_hz <= 0:
            raise ConfigError(f"rates must be > 0 Hz, got tracker {tracker_hz}, glove {glove_hz}")
        self.wrist, self.glove = wrist, glove
        self.periods = {"wrist": int(1e9 / tracker_hz), "glove": int(1e9 / glove_hz)}
        self._next = {"wrist": 0, "glove": 0}
        self.duration_s = duration_s

    def _publish_until(self, t_rel_ns: int, t0_ns: int) -> int:
        for kind in ("wrist", "glove"):
            while self._next[kind] <= t_rel_ns:
                due = self._next[kind]
                t = due * 1e-9
                if self.duration_s is not None and t > self.duration_s:
                    self.done.set()
                    break
                for side in SIDES:
                    if kind == "wrist":
                        pose = self.wrist(side, t)
                        self.state.update_wrist(side, pose, pose is not None, t_ns=t0_ns + due)
                    else:
                        deg = self.glove(side, t)
                        rad = None if deg is None else np.deg2rad(deg)
                        self.state.update_glove(side, rad, deg is not None, t_ns=t0_ns + due)
                self._next[kind] += self.periods[kind]
        return min(self._next.values()) - t_rel_ns


def frames_from_recording(path: str | Path, fps: float = 30.0) -> Iterator[OperatorFrame]:
    """Operator frames at ``fps`` from a recorded stream, on a virtual clock (as fast as they are read)."""
    player = ReplayOperator(path)
    period = round(1e9 / fps)
    t0 = 1_000_000_000_000  # an arbitrary virtual epoch, far from 0 so "stale" checks behave
    k = 0
    while True:
        t = k * period
        player.advance_to(t0 + t, t0)
        yield player.latest(t0 + t)
        if player.done.is_set():
            return
        k += 1
