"""Policy rollouts on the simulated rig: run one, or replay the last, with the Dreamer's imagination.

A rollout runs on its own thread: every control step the policy (``lima.policy.Policy``) returns an
action chunk from the newest observation, the rig executes its first action (receding horizon, as the
runtime is built for), and the step is kept in memory for replay. The Dreamer's intent is caught where
the runtime calls it; its future-view slots are decoded with the visual tokenizer, so the panel shows
what the model imagines each camera will see next to what the camera sees. The chunk chart shows, for
one joint, the chunk executed at the previous step against the one that replaced it (the next one),
which is why the chart trails the rig by one control step.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import viser
import viser.uplot as uplot

from dashboard.latest_value import LatestValue
from dashboard.live_sample import LiveSample
from robots.errors import ConfigError
from robots.layout import JOINT_NAMES
from robots.sim_rig import SimRig, SimRigConfig

_LINEAR_X = {"x": uplot.Scale(time=False, auto=True)}  # seconds / steps, not dates


@dataclass
class RolloutStep:
    step: int
    t_ns: int
    q: np.ndarray  # (56,) measured before the action
    command: np.ndarray  # (56,) the chunk's first action, as sent
    chunk: np.ndarray  # (K, 56) the chunk returned this step
    images: dict[str, np.ndarray]  # real views this step
    imagined: dict[str, np.ndarray]  # decoded imagined future views of the newest intent
    intent_step: int  # step at which that intent's Dreamer refresh started
    act_ms: float  # wall time of policy.act this step
    dreamer_ms: float  # the newest Dreamer run's wall time
    refiner_ms: float  # this step's Refiner wall time
    objects: dict[str, np.ndarray] = field(default_factory=dict)


def decode_imagined(model, z_int: torch.Tensor) -> dict[str, np.ndarray]:
    """The intent's future-view slots through the tokenizer's decoder, (H, W, 3) uint8 per camera."""
    from lima.processor_lima import FUTURE_SLOT

    out = {}
    with torch.no_grad():
        for cam, slot in FUTURE_SLOT.items():
            lat = model.processor.dream.slot(z_int[:1], slot)
            img = model.tokenizer.decode(lat)[0].clamp(0, 1).permute(1, 2, 0).numpy()
            out[cam] = (img * 255).round().astype(np.uint8)
    return out


class RolloutRunner:
    """One policy on one simulated rig; ``run`` executes a rollout and keeps its trace."""

    def __init__(self, run: Path, task: str = "stack_cup", instruction: str | None = None):
        from lima.policy import Policy

        self.policy = Policy.load(run, instruction=instruction)
        size = self.policy.config.image_size
        self.rig = SimRig(SimRigConfig(task=task, image_size=(size, size), cameras=self.policy.cameras))
        if not self.policy.instruction and self.rig.task is not None:
            self.policy.instruction = self.rig.task.instruction
        self._intent: tuple[int, torch.Tensor] | None = None
        self._lock = threading.Lock()
        dream = self.policy.runtime.dream_fn

        def dream_and_keep(obs: dict) -> torch.Tensor:
            z = dream(obs)
            with self._lock:
                started = self.policy.runtime.stats.dreamer_started_at[-1]
                self._intent = (started, z)
            return z

        self.policy.runtime.dream_fn = dream_and_keep
        self.trace: list[RolloutStep] = []
        self.stop = threading.Event()

    def run(self, steps: int, seed: int = 0, on_step: Callable[[RolloutStep], None] | None = None) -> None:
        if steps < 1:
            raise ConfigError(f"steps must be >= 1, got {steps}")
        self.stop.clear()
        self.trace = []
        obs = self.rig.reset(seed)
        self.policy.reset(seed=seed)
        decoded: tuple[int, dict[str, np.ndarray]] = (-1, {})
        for k in range(steps):
            if self.stop.is_set():
                break
            t0 = time.perf_counter()
            chunk = self.policy.act(obs)
            act_ms = (time.perf_counter() - t0) * 1e3
            with self._lock:
                intent = self._intent
            if intent is not None and intent[0] != decoded[0]:
                decoded = (intent[0], decode_imagined(self.policy.model, intent[1]))
            stats = self.policy.runtime.stats
            report = self.rig.command(chunk[0])
            step = RolloutStep(
                step=k, t_ns=obs.t_ns, q=obs.q.copy(), command=report.target.copy(), chunk=chunk,
                images=dict(obs.images), imagined=decoded[1], intent_step=decoded[0], act_ms=act_ms,
                dreamer_ms=stats.dreamer_s[-1] * 1e3 if stats.dreamer_s else float("nan"),
                refiner_ms=stats.refiner_s[-1] * 1e3, objects=self.rig.object_poses(),
            )  # fmt: skip
            self.trace.append(step)
            if on_step is not None:
                on_step(step)
            self.rig.step()
            obs = self.rig.observe()

    def close(self) -> None:
        self.stop.set()
        self.policy.close()
        self.rig.close()


def rollout_sample(s: RolloutStep) -> LiveSample:
    diag = {"act_ms": s.act_ms, "dreamer_ms": s.dreamer_ms, "refiner_ms": s.refiner_ms}
    return LiveSample(
        t_ns=s.t_ns, step=s.step, q=s.q, command=s.command, images=s.images, object_poses=s.objects,
        diagnostics=diag, origin="rollout",
    )  # fmt: skip


class RolloutPanel:
    """Run / stop / replay controls, real and imagined views, the chunk chart and per-chunk latency."""

    def __init__(
        self,
        server: viser.ViserServer,
        run: Path | None,
        publish: Callable[[LiveSample], None],
        show_pose: Callable[[np.ndarray, dict], None],
        task: str = "stack_cup",
    ):
        self.server, self.run_dir, self.publish, self.show_pose, self.task = (
            server,
            run,
            publish,
            show_pose,
            task,
        )
        gui = server.gui
        self.run_text = gui.add_text("policy run", str(run or ""))
        self.seconds = gui.add_number("seconds", 3.0, min=0.1, max=600.0, step=0.1)
        self.seed = gui.add_number("seed", 0, min=0, max=2**31 - 1, step=1)
        self.start = gui.add_button("Run rollout", color="green")
        self.stop_btn = gui.add_button("Stop rollout", color="red")
        self.status = gui.add_markdown("no rollout yet" if run else "no policy: start with `--policy RUN`")
        self.replay = gui.add_slider("rollout step", min=0, max=1, step=1, initial_value=0, disabled=True)
        blank = np.zeros((8, 8, 3), np.uint8)
        with gui.add_folder("real vs imagined"):
            self.real = {
                c: gui.add_image(blank, label=f"{c} (real, now)")
                for c in ("head", "left_wrist", "right_wrist")
            }
            self.dream = {c: gui.add_image(blank, label=f"{c} (imagined future)") for c in self.real}
        self.joint = gui.add_dropdown("chunk joint", JOINT_NAMES, initial_value="right_shoulder_lift")
        self.chart = gui.add_uplot(
            (np.zeros(1), np.zeros(1), np.zeros(1)),
            (
                uplot.Series(label="step ahead"),
                uplot.Series(label="executing", stroke="#1c7ed6", width=2),
                uplot.Series(label="next", stroke="#e8590c", width=2),
            ),
            title="action chunks (rad)",
            scales=_LINEAR_X,
            aspect=2.0,
        )
        self.runner: RolloutRunner | None = None
        # one worker thread owns the runner: the rig's GL context must be made, used and freed there
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="rollout")
        self.job: Future | None = None
        self.error: str | None = None
        self._prev_chunk: np.ndarray | None = None
        self.latest: LatestValue[tuple[np.ndarray | None, RolloutStep]] = LatestValue()
        self._seen = 0
        self.start.on_click(lambda _: self.launch())
        self.stop_btn.on_click(lambda _: self.runner and self.runner.stop.set())
        self.replay.on_update(lambda _: self._replayed())

    @property
    def running(self) -> bool:
        return self.job is not None and not self.job.done()

    def launch(self) -> None:
        if self.running:
            return
        text = self.run_text.value.strip()
        if not text:
            self.status.content = "⚠ no policy run given"
            return
        self.error = None
        self.job = self._pool.submit(self._work, Path(text))

    def _work(self, run: Path) -> None:
        try:
            if self.runner is None or self.run_dir != run:
                if self.runner is not None:
                    self.runner.close()
                self.status.content = f"loading `{run}` ..."
                self.runner, self.run_dir = RolloutRunner(run, self.task), run
            steps = max(1, round(float(self.seconds.value) * self.runner.rig.fps))
            self.replay.disabled = True
            self._prev_chunk = None
            self.runner.run(steps, int(self.seed.value), self._on_step)
            n = len(self.runner.trace)
            self.replay.max, self.replay.disabled = max(n - 1, 1), n < 2
            self.status.content = self._summary() + "\n\nfinished: scrub **rollout step** to replay"
        except Exception as exc:  # shown in the panel; the dashboard keeps serving
            self.error = f"{type(exc).__name__}: {exc}"
            self.status.content = f"⚠ rollout failed: {self.error}"

    def _on_step(self, s: RolloutStep) -> None:
        """On the rollout thread: hand over, never draw (drawing is the dashboard thread's job)."""
        self.publish(rollout_sample(s))
        prev, self._prev_chunk = self._prev_chunk, s.chunk
        self.latest.publish((prev, s))

    def refresh(self) -> None:
        """On the dashboard thread: show the newest rollout step, if there is one."""
        self._seen, item = self.latest.take(self._seen)
        if item is None:
            return
        prev, s = item
        self.show_step(s)
        self.status.content = self._summary(s)
        if prev is not None:
            self._draw_chunks(prev, s.chunk)

    def _summary(self, s: RolloutStep | None = None) -> str:
        tr = self.runner.trace if self.runner else []
        s = s or (tr[-1] if tr else None)
        if s is None:
            return "no steps"
        act = np.array([x.act_ms for x in tr]) if tr else np.array([s.act_ms])
        return (
            f"step {s.step} · act {s.act_ms:.0f} ms (median {np.median(act):.0f}, max {act.max():.0f}) · "
            f"Dreamer {s.dreamer_ms:.0f} ms · Refiner {s.refiner_ms:.0f} ms · "
            f"intent from step {s.intent_step}"
        )

    def _draw_chunks(self, executing: np.ndarray, nxt: np.ndarray) -> None:
        j = JOINT_NAMES.index(self.joint.value)
        x = np.arange(len(nxt), dtype=float)
        # the executing chunk one step on lines up with the next chunk's first step
        ex = np.concatenate([executing[1:, j], [np.nan]])
        self.chart.data = (x, ex, nxt[:, j].astype(float))

    def show_step(self, s: RolloutStep) -> None:
        for c, img in s.images.items():
            if c in self.real:
                self.real[c].image = img
        for c, img in s.imagined.items():
            if c in self.dream:
                self.dream[c].image = img

    def _replayed(self) -> None:
        if self.runner is None or self.running or not self.runner.trace:
            return
        tr = self.runner.trace
        i = int(np.clip(self.replay.value, 0, len(tr) - 1))
        self.show_pose(tr[i].q, tr[i].objects)
        self.show_step(tr[i])
        self.status.content = self._summary(tr[i])
        if i + 1 < len(tr):
            self._draw_chunks(tr[i].chunk, tr[i + 1].chunk)

    def close(self) -> None:
        if self.runner is not None:
            self.runner.stop.set()
            self._pool.submit(self.runner.close).result(timeout=60)
        self._pool.shutdown(wait=True)
