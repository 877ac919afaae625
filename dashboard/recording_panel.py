"""Recording controls: the dashboard's buttons drive a recording session through a ``QueueControl``.

The session (``teleop.recording.record_episodes``) runs on its own thread and polls the control
without blocking; the buttons only push commands. What the panel shows comes from the session's
``on_tick`` watcher and its log lines, read through latest-value slots, and from the output folder
itself (the episode counter counts finished files, so it is right even for episodes kept earlier).
"""

from __future__ import annotations

import shutil
import threading
from pathlib import Path

import viser

from dashboard.latest_value import LatestValue
from teleop.recording import SessionTick
from teleop.session_control import Command, QueueControl

LOW_DISK_BYTES = 2 * 1024**3  # warn below this much free space in the output folder


class DashboardControl(QueueControl):
    """A session control fed by the dashboard; its instruction field is read at each episode start."""

    def __init__(self, instruction: str = "") -> None:
        super().__init__()
        self._instruction = instruction
        self._lock = threading.Lock()

    @property
    def instruction(self) -> str:
        with self._lock:
            return self._instruction

    @instruction.setter
    def instruction(self, text: str) -> None:
        with self._lock:
            self._instruction = text


class RecordingPanel:
    """Task, instruction, start / stop / keep / discard / re-record / quit, and the session's status."""

    BUTTONS = (
        ("Start", Command.START, "green"),
        ("Stop", Command.STOP, "red"),
        ("Keep", Command.KEEP, "teal"),
        ("Success", Command.KEEP_SUCCESS, "green"),
        ("Failure", Command.KEEP_FAILURE, "red"),
        ("Discard", Command.DISCARD, "orange"),
        ("Re-record", Command.RERECORD, "yellow"),
        ("Quit", Command.QUIT, "gray"),
    )

    def __init__(self, server: viser.ViserServer, control: DashboardControl, out: Path, task: str):
        self.control, self.out = control, Path(out)
        gui = server.gui
        gui.add_text("task", task, disabled=True)
        self.instruction = gui.add_text("instruction", control.instruction)
        self.instruction.on_update(lambda _: setattr(control, "instruction", self.instruction.value))
        self.buttons: dict[Command, viser.GuiButtonHandle] = {}
        for label, cmd, color in self.BUTTONS:
            b = gui.add_button(label, color=color)
            b.on_click(lambda _e, c=cmd: self.control.push(c))
            self.buttons[cmd] = b
        self.status = gui.add_markdown("no session yet")
        self.ticks: LatestValue[SessionTick] = LatestValue()
        self.messages: LatestValue[str] = LatestValue()
        self._seen = self._msg_seen = 0
        self._tick: SessionTick | None = None
        self._message: str | None = None

    # --- called on the session's thread: copy and return ---------------------------------------------
    def on_tick(self, tick: SessionTick) -> None:
        self.ticks.publish(tick)

    def log(self, message: str) -> None:
        print(message, flush=True)
        self.messages.publish(message)

    # --- called on the dashboard thread ----------------------------------------------------------------
    def episode_files(self) -> list[Path]:
        return sorted(self.out.glob("episode_*.h5")) if self.out.is_dir() else []

    def refresh(self) -> None:
        self._seen, tick = self.ticks.take(self._seen)
        if tick is not None:
            self._tick = tick
        self._msg_seen, message = self.messages.take(self._msg_seen)
        if message is not None:
            self._message = message
        tick, message = self._tick, self._message
        where = self.out if self.out.exists() else self.out.parent
        free = shutil.disk_usage(where if where.exists() else Path.cwd()).free
        lines = [
            f"**{'recording' if self.control.recording else 'idle'}** · episodes in folder: "
            f"**{len(self.episode_files())}** · free disk: {free / 1024**3:.1f} GiB",
        ]
        if tick is not None:
            lines.append(f"episode {tick.episode}/{tick.episodes} · kept {tick.kept} · tick {tick.k}")
            dropped = {k: v for k, v in tick.counts.items() if v and ("dropped" in k or "late" in k)}
            if dropped:
                lines.append(
                    "⚠ dropped samples: " + ", ".join(f"{k} {v}" for k, v in sorted(dropped.items()))
                )
        if free < LOW_DISK_BYTES:
            lines.append(f"⚠ low disk space in {where}")
        if message:
            lines.append(f"`{message.strip()}`")
        self.status.content = "\n\n".join(lines)
