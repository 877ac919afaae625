"""``Dashboard``: the viser server, its panels, and the one thread that draws.

Producers (a recording session's loop, a rollout) only ``publish`` into a latest-value slot and
return; the dashboard thread wakes at ``scene_hz``, takes the newest sample and updates the scene,
images, plots and texts at their own rates. viser broadcasts every update to all connected browser
tabs, so several can watch at once at no extra cost to the producer.

The control loop goes first: a :class:`~dashboard.rate_governor.RateGovernor` scales the scene and
image rates down while the loop's achieved rate falls below its nominal rate (every update makes each
open tab re-render, which costs CPU on a machine without a GPU). The dashboard's threads (its drawing
thread and viser's server threads) run at ``thread_nice``, by default the normal priority: below it,
a dashboard thread preempted while holding the interpreter lock makes the loop wait for it (priority
inversion; measured: more late ticks at nice 10 than at 0). To put the loop ahead of browsers on the
same machine, raise the loop's priority instead (``lima-teleop record --loop-nice``).
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import viser

from dashboard.config import DashboardConfig, exposure_warning
from dashboard.episode_browser import EpisodeBrowser
from dashboard.joint_plot import JointHistory, JointPlot
from dashboard.latest_value import LatestValue
from dashboard.live_sample import LiveSample, sample_from_tick
from dashboard.operator_view import OperatorView
from dashboard.rate_governor import RateGovernor
from dashboard.recording_panel import DashboardControl, RecordingPanel
from dashboard.rig_scene import RigKinematics, RigSceneView
from dashboard.rollout_panel import RolloutPanel
from robots.rig_description import RigDescription
from robots.sim_rig import SimRig
from teleop.recording import SessionTick
from teleop.thread_priority import start_thread_at_nice

VIEWS = ("live", "episode", "rollout replay")
CAMERAS = ("head", "left_wrist", "right_wrist")


class Dashboard:
    def __init__(
        self,
        config: DashboardConfig | None = None,
        *,
        description: RigDescription | None = None,
        task: str | None = "stack_cup",
        episodes: Path | None = None,
        policy: Path | None = None,
        recording: tuple[DashboardControl, Path] | None = None,
        R_rig_tracking: np.ndarray | None = None,
        log: Callable[[str], None] = print,
    ):
        self.config = config = config or DashboardConfig()
        self.server = self._start_server(config)
        self.port = self.server.get_port()
        self.url = f"http://{'127.0.0.1' if config.host in ('0.0.0.0', '::') else config.host}:{self.port}"
        warning = exposure_warning(config)
        if warning:
            log(warning)
        log(f"[dashboard] open {self.url}")
        s = self.server
        s.scene.set_up_direction("+z")
        s.initial_camera.position = (1.7, -1.1, 1.2)
        s.initial_camera.look_at = (0.15, 0.0, 0.25)
        s.scene.add_grid("/floor", width=3.0, height=3.0, position=(0.0, 0.0, -0.76), cell_size=0.25)
        self.kinematics = RigKinematics(description, task)
        self.rig = RigSceneView(s, self.kinematics)
        self.operator = OperatorView(s, R_rig_tracking)
        self.live: LatestValue[LiveSample] = LatestValue()
        self._seen = 0
        self.history = JointHistory(max(2, round(config.plot_window_s * 30)))
        self._rate = collections.deque(maxlen=64)  # (t_ns, step) of samples drawn, for the loop rate
        self.view = s.gui.add_dropdown("3D view shows", VIEWS, initial_value="live")
        tabs = s.gui.add_tab_group()
        with tabs.add_tab("Live"):
            self.diag = s.gui.add_markdown("waiting for a control loop ...")
            with s.gui.add_folder("cameras"):
                blank = np.zeros((8, 8, 3), np.uint8)
                q = config.jpeg_quality
                self.images = {
                    c: s.gui.add_image(blank, label=c, format="jpeg", jpeg_quality=q) for c in CAMERAS
                }
            with s.gui.add_folder("joints"):
                self.plot = JointPlot(s, "live")
        self.recording: RecordingPanel | None = None
        if recording is not None:
            with tabs.add_tab("Record"):
                self.recording = RecordingPanel(s, recording[0], recording[1], task or "none")
        with tabs.add_tab("Episodes"):
            self.episodes = EpisodeBrowser(s, episodes, lambda q, o: self.show_pose(q, o, "episode"))
        with tabs.add_tab("Rollouts"):
            self.rollouts = RolloutPanel(
                s,
                policy,
                self.publish,
                lambda q, o: self.show_pose(q, o, "rollout replay"),
                task or "stack_cup",
            )
        self.rollouts.start.on_click(lambda _: setattr(self.view, "value", "live"))
        self.frames_drawn = 0  # live samples drawn into the scene
        self.governor = RateGovernor(nominal_hz=config.loop_hz)
        self._stop = threading.Event()
        self._thread = start_thread_at_nice(self._draw_loop, config.thread_nice, "dashboard")

    @staticmethod
    def _start_server(config: DashboardConfig) -> viser.ViserServer:
        """viser's server, started from a thread at the dashboard's priority (its threads inherit it)."""
        box: dict[str, viser.ViserServer | BaseException] = {}

        def start() -> None:
            try:
                box["server"] = viser.ViserServer(
                    host=config.host, port=config.port, label="LiMA", verbose=False
                )
            except BaseException as exc:  # re-raised on the caller's thread
                box["server"] = exc

        start_thread_at_nice(start, config.thread_nice, "dashboard-start").join()
        server = box["server"]
        if isinstance(server, BaseException):
            raise server
        return server

    # --- producers (any thread; never wait) -------------------------------------------------------
    def publish(self, sample: LiveSample) -> None:
        self.live.publish(sample)

    def session_watcher(self, rig: SimRig | None = None) -> Callable[[SessionTick], None]:
        """An ``on_tick`` for ``record_episodes``: copies the tick into a sample and returns."""

        def watch(tick: SessionTick) -> None:
            objects = rig.object_poses() if rig is not None else None
            lat = tick.stats.latency_ns[-1] * 1e-6 if tick.stats.latency_ns else float("nan")
            st = tick.stats
            extra = {"latency_ms": lat, "arm_hold_ticks": st.arm_hold_ticks,
                     "hand_hold_ticks": st.hand_hold_ticks, "late_ticks": st.late_ticks}  # fmt: skip
            self.live.publish(
                sample_from_tick(
                    tick.k, tick.obs, tick.result, operator=tick.operator, objects=objects, extra=extra
                )
            )
            if self.recording is not None:
                self.recording.on_tick(tick)

        return watch

    # --- the dashboard thread ---------------------------------------------------------------------------
    def show_pose(self, q: np.ndarray, objects: dict | None, view: str) -> None:
        if self.view.value != view:
            self.view.value = view
        self.rig.objects_visible(bool(objects))
        self.rig.show(q, objects)

    def _draw_loop(self) -> None:
        c = self.config
        next_image = next_text = 0.0
        last = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            if not self._rate or time.monotonic_ns() - self._rate[-1][0] > 2e9:
                self.governor.reset()  # no loop has published for 2 s: the next one starts at full rate
            elif c.adaptive:
                self.governor.update(self.loop_rate(), now)
            scale = self.governor.scale
            period = 1.0 / (c.scene_hz * scale)
            try:
                self._seen, sample = self.live.take(self._seen)
                if sample is not None:
                    self._draw_sample(sample, images=now >= next_image)
                    if now >= next_image:
                        next_image = now + 1.0 / (c.image_hz * scale)
                self.episodes.advance(now - last)
                if now >= next_text:
                    next_text = now + 1.0 / c.text_hz
                    self._draw_text()
            except Exception as exc:  # a drawing bug must not kill the dashboard; it is shown instead
                self.diag.content = f"⚠ dashboard error: {type(exc).__name__}: {exc}"
            last = now
            self._stop.wait(max(0.0, period - (time.perf_counter() - now)))

    def _draw_sample(self, sample: LiveSample, images: bool) -> None:
        self.history.push(sample.t_ns * 1e-9, sample.q, sample.command)
        self._rate.append((sample.t_ns, sample.step))
        if self.view.value == "live":
            self.rig.objects_visible(bool(sample.object_poses))
            self.rig.show(sample.q, sample.object_poses)
            self.frames_drawn += 1
        if sample.operator is not None:
            self.operator.show(sample.operator)
        if images:
            for cam, img in sample.images.items():
                if cam in self.images:
                    self.images[cam].image = img
        self._last = sample

    def loop_rate(self, window_s: float = 1.0) -> float:
        """Control steps per second of the producer, over the samples drawn in the last ``window_s``."""
        if len(self._rate) < 2:
            return float("nan")
        t1, k1 = self._rate[-1]
        t0, k0 = next(((t, k) for t, k in self._rate if t1 - t <= window_s * 1e9), self._rate[0])
        return (k1 - k0) / ((t1 - t0) * 1e-9) if t1 > t0 and k1 > k0 else float("nan")

    def _draw_text(self) -> None:
        if self.recording is not None:
            self.recording.refresh()
        self.rollouts.refresh()
        sample = getattr(self, "_last", None)
        if sample is None:
            return
        t, cmd, q = self.history.arrays()
        self.plot.show(t - t[-1], cmd, q)
        d = sample.diagnostics
        tabs = len(self.server.get_clients())
        rows = [
            f"**{sample.origin}** · step {sample.step} · loop **{self.loop_rate():.1f} Hz** · "
            f"dashboard skipped {self.live.overwritten} samples · {tabs} tabs"
        ]
        if self.governor.scale < 1.0:
            rows[0] += f" · updates slowed to {100 * self.governor.scale:.0f}% (the loop is behind)"
        if d:
            cells = (f"| {k} | {v:.2f} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in d.items())
            rows.append("| figure | value |\n|---|---|\n" + "\n".join(cells))
        self.diag.content = "\n\n".join(rows)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.rollouts.close()
        self.server.stop()
