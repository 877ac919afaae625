"""The episode browser: a folder's episodes with their metadata, and a time scrubber that replays one.

Scrubbing or playing (at any speed) poses the 3D rig from the recorded state, shows the three camera
frames of that instant and the recorded commanded-vs-measured curves. Episodes do not record the
objects' poses, so the replayed scene shows the robot only.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import viser

from dashboard.joint_plot import JointPlot
from recorder.episode_file import inspect_episode, load_episode
from recorder.errors import EpisodeFormatError

SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x", "8x")
NONE = "(none)"


class EpisodeBrowser:
    def __init__(
        self,
        server: viser.ViserServer,
        directory: Path | None,
        show_pose: Callable[[np.ndarray, dict | None], None],
    ):
        self.server, self.directory, self.show_pose = server, directory, show_pose
        gui = server.gui
        self.folder = gui.add_text("folder", str(directory or ""))
        self.pick = gui.add_dropdown("episode", (NONE,))
        self.rescan = gui.add_button("Rescan folder", icon=None)
        self.meta = gui.add_markdown("no episode loaded")
        self.slider = gui.add_slider("frame", min=0, max=1, step=1, initial_value=0, disabled=True)
        self.play = gui.add_button("Play / pause", disabled=True)
        self.speed = gui.add_dropdown("speed", SPEEDS, initial_value="1x")
        with gui.add_folder("episode cameras"):
            blank = np.zeros((8, 8, 3), np.uint8)
            self.images = {c: gui.add_image(blank, label=c) for c in ("head", "left_wrist", "right_wrist")}
        with gui.add_folder("episode joints"):
            self.plot = JointPlot(server, "episode")
        self.plot.joint.on_update(lambda _: self._plot())
        self.episode: dict | None = None
        self.path: Path | None = None
        self.playing = False
        self._pos = 0.0  # fractional frame while playing
        self._lock = threading.Lock()  # advance() runs on the dashboard thread, toggles come from clients
        self.frame_shown = -1
        self.rescan.on_click(lambda _: self.scan())
        self.folder.on_update(lambda _: self.scan())
        self.pick.on_update(lambda _: self._picked())
        self.slider.on_update(lambda _: self.show_frame(int(self.slider.value)))
        self.play.on_click(lambda _: self._toggle())
        self.scan()

    def scan(self) -> list[Path]:
        text = self.folder.value.strip()
        self.directory = Path(text) if text else None
        files = (
            sorted(self.directory.glob("episode_*.h5")) if self.directory and self.directory.is_dir() else []
        )
        self.pick.options = (NONE, *(p.name for p in files)) if files else (NONE,)
        if not files:
            self.meta.content = (
                f"no finished episodes in `{self.directory}`" if self.directory else "no folder"
            )
        return files

    def _picked(self) -> None:
        if self.pick.value == NONE or self.directory is None:
            return
        self.load(self.directory / self.pick.value)

    def load(self, path: Path) -> None:
        """Read one episode (decoded images included) and show its first frame."""
        try:
            summary = inspect_episode(path)
            ep = load_episode(path, images=True)
        except EpisodeFormatError as exc:
            self.meta.content = f"⚠ {exc}"
            return
        self.episode, self.path, self.playing = ep, Path(path), False
        n = len(ep["t_ns"])
        attrs = ep["attrs"]
        self.meta.content = (
            f"**{path.name}** — {summary.frames} frames, {summary.duration_s:.1f} s at "
            f"{summary.fps_nominal:.0f} fps\n\n"
            f"task `{summary.task}` · instruction: {summary.instruction or '-'}\n\n"
            f"operator `{attrs.get('operator', '?')}` · success: "
            f"{summary.success if summary.success_known else 'unknown'} · stages: "
            f"{json.dumps(summary.stages)}\n\ncounts: {json.dumps(summary.counts)}"
        )
        self.slider.max = max(n - 1, 1)
        self.slider.disabled = self.play.disabled = n < 1
        self._plot()
        self.frame_shown = -1
        if self.slider.value != 0:
            self.slider.value = 0  # its callback shows frame 0
        else:
            self.show_frame(0)

    def _plot(self) -> None:
        if self.episode is None:
            return
        t = (self.episode["t_ns"] - self.episode["t_ns"][0]) * 1e-9
        self.plot.show(t, self.episode["action"], self.episode["state"])

    def show_frame(self, i: int) -> None:
        if self.episode is None:
            return
        i = int(np.clip(i, 0, len(self.episode["t_ns"]) - 1))
        poses, names = self.episode.get("object_poses"), self.episode.get("object_names", [])
        objects = {n: poses[i, k] for k, n in enumerate(names)} if poses is not None else None
        self.show_pose(self.episode["state"][i], objects)  # episodes recorded in simulation hold objects
        for cam, frames in self.episode["images"].items():
            if cam in self.images:
                self.images[cam].image = frames[i]
        self.frame_shown = i

    def _toggle(self) -> None:
        with self._lock:
            self.playing = not self.playing and self.episode is not None
            self._pos = float(self.slider.value)

    def advance(self, dt: float) -> None:
        """Move the scrubber on while playing (the dashboard thread calls it; so may a test)."""
        with self._lock:  # a stale position must never overwrite a newer one
            if not self.playing or self.episode is None:
                return
            fps = float(self.episode["attrs"].get("fps", 30.0))
            self._pos += dt * fps * float(self.speed.value.rstrip("x"))
            last = len(self.episode["t_ns"]) - 1
            if self._pos >= last:
                self._pos, self.playing = float(last), False
            self.slider.value = int(self._pos)
