"""Operator controls of a recording session: start, stop, keep, discard, re-record, quit.

``KeyboardControl`` reads single key presses from the terminal without blocking the loop (a thread in
cbreak mode): ``space`` start/stop, ``k`` keep, ``s`` / ``f`` keep as a success / failure (the
operator's verdict, for a rig that cannot judge the task), ``d`` discard, ``r`` re-record, ``q`` quit.
``AutoControl`` drives the same session without a person: start, record for the episode length, keep.
Anything else (the dashboard, a test) can push :class:`Command` values into a ``QueueControl``.
"""

from __future__ import annotations

import enum
import queue
import sys
import threading
from collections.abc import Callable

from robots.errors import ConfigError
from teleop.errors import StationError


class Command(enum.Enum):
    START = "start"
    STOP = "stop"
    KEEP = "keep"  # where the rig judges the task (simulation) its verdict is kept; else unjudged
    KEEP_SUCCESS = "keep_success"  # the operator's verdict, for a rig that cannot judge (hardware)
    KEEP_FAILURE = "keep_failure"
    DISCARD = "discard"
    RERECORD = "rerecord"
    QUIT = "quit"


KEYS = {
    " ": None, "k": Command.KEEP, "s": Command.KEEP_SUCCESS, "f": Command.KEEP_FAILURE,
    "d": Command.DISCARD, "r": Command.RERECORD, "q": Command.QUIT,
}  # fmt: skip
HELP = (
    "[space] start/stop  [k] keep  [s] / [f] keep as success / failure  [d] discard  [r] re-record  [q] quit"
)


class QueueControl:
    """Commands pushed by anyone (dashboard, tests); ``poll`` never blocks."""

    def __init__(self) -> None:
        self._q: queue.Queue[Command] = queue.Queue()
        self.auto = False
        self.recording = False  # kept up to date by the session (space toggles start/stop)

    def push(self, cmd: Command) -> None:
        self._q.put(cmd)

    def poll(self) -> Command | None:
        try:
            return self._q.get_nowait()
        except queue.Empty:
            return None

    def wait(self, timeout: float | None = None) -> Command | None:
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None

    def close(self) -> None:
        pass


class AutoControl(QueueControl):
    """No person at the keyboard: every episode starts at once, runs its full length, and is kept."""

    def __init__(self) -> None:
        super().__init__()
        self.auto = True


class KeyboardControl(QueueControl):
    """Single key presses from the terminal (stdin must be a TTY)."""

    def __init__(self) -> None:
        super().__init__()
        if not sys.stdin.isatty():
            raise StationError("keyboard control needs a terminal; use --auto when stdin is not a TTY")
        import termios
        import tty

        self._bindings: dict[str, Callable[[], None]] = {}
        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self._stop = threading.Event()
        threading.Thread(target=self._read, name="keyboard", daemon=True).start()

    def _read(self) -> None:
        import select

        while not self._stop.is_set():
            ready, _, _ = select.select([sys.stdin], [], [], 0.1)
            if not ready:
                continue
            ch = sys.stdin.read(1).lower()
            if ch in self._bindings:
                try:
                    self._bindings[ch]()
                except Exception as exc:  # a binding's fault must not end the keyboard thread
                    print(f"[keys] {ch!r}: {exc}", file=sys.stderr, flush=True)
            elif ch == " ":
                self.push(Command.STOP if self.recording else Command.START)
            elif ch in KEYS and KEYS[ch] is not None:
                self.push(KEYS[ch])  # type: ignore[arg-type]

    def bind(self, key: str, action: Callable[[], None]) -> None:
        """Call ``action`` on the keyboard thread when ``key`` is pressed (a clutch pedal that types it)."""
        if key in KEYS:
            raise ConfigError(f"key {key!r} is a session key ({HELP})")
        self._bindings[key] = action

    def close(self) -> None:
        import termios

        self._stop.set()
        termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
