"""Per-thread CPU priority (Linux niceness), for a control loop sharing its CPUs with viewers.

On Linux, niceness belongs to a thread, and threads inherit it from the thread that starts them. So a
loop can run ahead of the dashboard in the same process: the dashboard lowers its own threads'
priority (always allowed), and the loop may raise its own (needs CAP_SYS_NICE, e.g. root, or an
``ulimit -e`` / ``rtprio`` grant); the browsers watching, other processes, keep the default.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path

from robots.errors import ConfigError


def thread_nice() -> int:
    """The calling thread's niceness."""
    return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())


def set_thread_nice(nice: int) -> tuple[bool, str]:
    """Set the calling thread's niceness (-20 highest .. 19 lowest); threads it starts later inherit it.

    Returns (done, message). Raising priority without the privilege is refused by the kernel; the
    thread then keeps its priority and the message says why, instead of raising.
    """
    if not -20 <= nice <= 19:
        raise ConfigError(f"nice must be in [-20, 19], got {nice}")
    before = thread_nice()
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except PermissionError:
        return False, (
            f"could not set nice {nice} (kept {before}): raising priority needs CAP_SYS_NICE "
            "(run as root, or grant it with 'ulimit -e' / limits.conf 'nice')"
        )
    return True, f"thread nice {before} -> {nice}"


def start_thread_at_nice(target, nice: int, name: str) -> threading.Thread:
    """Start ``target`` on a new thread running at niceness ``nice`` or lower priority (never higher
    than its starter's, so it needs no privilege); threads it starts inherit that."""

    def run() -> None:
        set_thread_nice(max(nice, thread_nice()))
        target()

    t = threading.Thread(target=run, name=name, daemon=True)
    t.start()
    return t


def set_loop_nice(nice: int) -> tuple[bool, str]:
    """The control loop's priority: the calling thread, and the renderer threads it relies on.

    Mesa's software renderer (llvmpipe) starts its rasterizer threads once per process, when the first
    EGL display opens, and they keep the niceness of that moment; a loop that raises its priority
    afterwards would still wait on renders done at the old one. So existing ``llvmpipe-*`` threads are
    given the same niceness.
    """
    done, msg = set_thread_nice(nice)
    if not done:
        return done, msg
    render = [int(t.name) for t in Path("/proc/self/task").iterdir() if _comm(t).startswith("llvmpipe")]
    for tid in render:
        os.setpriority(os.PRIO_PROCESS, tid, nice)
    if render:
        msg += f"; {len(render)} renderer threads too"
    group = _set_autogroup_nice(nice) if nice < 0 else ""  # raising only: the group is the whole session
    return True, msg + (f"; {group}" if group else "")


@contextlib.contextmanager
def loop_priority(nice: int | None) -> Iterator[str]:
    """``set_loop_nice(nice)`` for the duration of a block (None: leave it), then back as it was.

    Yields the message. Restoring matters for the session's autogroup: it outlives this process and
    would leave the terminal that started the loop running at the raised priority.
    """
    if nice is None:
        yield "unchanged"
        return
    before, group_before = thread_nice(), autogroup_nice()
    done, msg = set_loop_nice(nice)
    try:
        yield msg
    finally:
        if done:
            set_loop_nice(before)
            if group_before is not None and autogroup_nice() != group_before:
                _set_autogroup_nice(group_before)


def autogroup_nice() -> int | None:
    """The niceness of this session's autogroup, or None without autogroup scheduling."""
    try:
        return int(Path("/proc/self/autogroup").read_text().split("nice")[1])
    except (OSError, IndexError, ValueError):
        return None


def _set_autogroup_nice(nice: int) -> str:
    """With the kernel's autogroup scheduling (most desktops), CPU time is first shared between
    sessions, and thread niceness only orders threads within one: a browser started in its own session
    gets its share whatever the loop's niceness. The session group's own niceness orders the groups;
    it applies to every process of this session (the terminal that started the loop, too)."""
    path = Path("/proc/self/autogroup")
    enabled = Path("/proc/sys/kernel/sched_autogroup_enabled")
    if not path.exists() or not enabled.exists() or enabled.read_text().strip() != "1":
        return ""
    try:
        path.write_text(str(nice))
    except OSError as exc:
        return f"autogroup nice unchanged ({exc.strerror})"
    return f"autogroup nice {nice}"


def _comm(task: Path) -> str:
    try:
        return (task / "comm").read_text().strip()
    except OSError:  # the thread ended meanwhile
        return ""
