"""Closed-loop evaluation on the simulated rig: ``lima eval``.

Each trial resets the rig with its own seed (trial ``i``: ``seed + i``) and rolls the policy out: the
policy is asked for a chunk, the first ``execute_steps`` actions are commanded one control period
each, then it is asked again (with ``ensemble`` it is asked every step and the running chunks are
ensembled: :mod:`workflows.chunk_execution`). A trial ends when the task's success has held for
``settle_seconds`` without a break, when the policy is done, or after ``max_seconds``; success is
judged at its end. A success that falls apart is not counted, and one that holds for a moment only (a
hand that let go of the cup and touches it again while it opens, before it backs off) does not end the
trial half-way through a release. Progress stages are latched by the task's tracker, as the paper's
PSR counts them.

The report (``report.json``) holds per-trial results and the paper's figures: SR, PSR, per-stage
success rates and the inference time (for LiMA the amortized time per Refiner update,
``(T_D + dT * T_R) / dT``) and, per trial, how close it came (:attr:`TrialResult.measures`).
Per-trial logs (``trials/trial_XXX.npz``: per-step time, state, action, stages, the objects' poses)
and rollout videos of the first trials (``videos/trial_XXX.mp4``, the head camera beside the right
wrist camera) are written next to it.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from robots.errors import ConfigError
from robots.layout import ARM_SLICES, HAND_SLICES
from robots.sim_rig import SimRig, SimRigConfig
from workflows.chunk_execution import ChunkExecution
from workflows.errors import HarnessError
from workflows.eval_policy import EvalPolicy
from workflows.machine import summary


@dataclass(frozen=True)
class EvalConfig:
    task: str = "stack_cup"  # registered simulated task
    trials: int = 20  # rollouts
    seed: int = 0  # trial i uses seed + i (replays use their episodes' seeds)
    max_seconds: float = 25.0  # simulated time limit per trial, s
    settle_seconds: float = 1.0  # how long success must hold without a break to end the trial early
    execute_steps: int = 8  # actions executed from each chunk before asking the policy again
    # temporal ensembling (workflows.temporal_ensemble): the policy is asked every step and the command
    # is the mean of the running chunks' actions for it, weighted exp(-ensemble * i) from the oldest;
    # needs execute_steps = 1. None: each chunk's first execute_steps actions as they come
    ensemble: float | None = None
    image_size: int = 128  # camera resolution the rig renders, px (square)
    video_trials: int = 2  # trials with a saved rollout video (the first ones)
    fps: float = 30.0  # control rate, Hz

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ConfigError(f"trials must be >= 1, got {self.trials}")
        if not self.max_seconds > 0:
            raise ConfigError(f"max_seconds must be > 0, got {self.max_seconds}")
        if self.settle_seconds < 0:
            raise ConfigError(f"settle_seconds must be >= 0, got {self.settle_seconds}")
        ChunkExecution(self.execute_steps, self.ensemble)  # names a bad execute_steps or ensemble
        if self.video_trials < 0:
            raise ConfigError(f"video_trials must be >= 0, got {self.video_trials}")


@dataclass
class TrialResult:
    trial: int
    seed: int
    success: bool
    stages: dict[str, bool]
    progress: float  # fraction of stages reached
    steps: int
    sim_seconds: float
    wall_seconds: float
    timing: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    video: str | None = None
    # how close a failure came: each task measure's min, max and final value over the trial (e.g.
    # ``cup_offset_m_min``), and how much the commanded targets move per step, mean over the joints of
    # |target_k+1 - target_k| in rad: a policy that dithers moves its targets more than it gets anywhere
    measures: dict[str, float] = field(default_factory=dict)


@dataclass
class EvalReport:
    policy: str
    task: str
    instruction: str
    stages: tuple[str, ...]
    config: dict
    trials: list[TrialResult]
    machine: str = ""

    @property
    def success_rate(self) -> float:
        return float(np.mean([t.success for t in self.trials]))

    @property
    def progress_success_rate(self) -> float:
        return float(np.mean([t.progress for t in self.trials]))

    def stage_rates(self) -> dict[str, float]:
        return {s: float(np.mean([t.stages[s] for t in self.trials])) for s in self.stages}

    def inference_time_s(self) -> float:
        """The paper's inference time: LiMA's amortized per-update time, else the mean per-call time."""
        for key in ("amortized_s", "inference_s", "retarget_s"):
            vals = [t.timing[key] for t in self.trials if key in t.timing and np.isfinite(t.timing[key])]
            if vals:
                return float(np.mean(vals))
        return float("nan")

    def measures_mean(self) -> dict[str, float]:
        """Each per-trial measure averaged over the trials that have it."""
        keys = sorted({k for t in self.trials for k in t.measures})
        return {k: float(np.mean([t.measures[k] for t in self.trials if k in t.measures])) for k in keys}

    def to_json(self) -> dict:
        return {
            "policy": self.policy,
            "task": self.task,
            "instruction": self.instruction,
            "stages": list(self.stages),
            "config": self.config,
            "machine": self.machine,
            "summary": {
                "trials": len(self.trials),
                "SR": self.success_rate,
                "PSR": self.progress_success_rate,
                "stage_rates": self.stage_rates(),
                "inference_time_ms": self.inference_time_s() * 1e3,
                "measures_mean": self.measures_mean(),
            },
            "trials": [asdict(t) for t in self.trials],
        }

    def format_tables(self) -> str:
        """The paper's two tables (main: SR, PSR, time; per-stage: P1.. and PSR) for this policy."""
        pct = lambda x: f"{100 * x:.1f}%"  # noqa: E731
        t_ms = self.inference_time_s() * 1e3
        lines = [
            f"{self.task}: {len(self.trials)} trials, policy {self.policy}",
            "",
            "| Method | SR | PSR | Time (ms) |",
            "|---|---|---|---|",
            f"| {self.policy} | {pct(self.success_rate)} | {pct(self.progress_success_rate)} | {t_ms:.1f} |",
            "",
            "| Method | "
            + " | ".join(f"P{i + 1} {s} (%)" for i, s in enumerate(self.stages))
            + " | PSR (%) |",
            "|---|" + "---|" * (len(self.stages) + 1),
            f"| {self.policy} | "
            + " | ".join(f"{100 * r:.1f}" for r in self.stage_rates().values())
            + f" | {100 * self.progress_success_rate:.1f} |",
        ]
        return "\n".join(lines)


def rollout(
    rig: SimRig,
    policy: EvalPolicy,
    seed: int,
    config: EvalConfig,
    video_path: Path | None = None,
    log_path: Path | None = None,
) -> TrialResult:
    """One closed-loop trial."""
    wall0 = time.perf_counter()
    obs = rig.reset(seed)
    instruction = rig.task.instruction if rig.task else ""
    policy.reset(seed, instruction)
    max_steps = round(config.max_seconds * rig.fps)
    settle = round(config.settle_seconds * rig.fps)
    writer = _VideoWriter(video_path, rig.fps) if video_path is not None else None
    log: dict[str, list] = {"t": [], "state": [], "action": [], "stages": [], "objects": []}
    object_names = list(rig.object_poses())
    measures: dict[str, list[float]] = {}
    execution = ChunkExecution(config.execute_steps, config.ensemble)
    success_since: int | None = None
    k = 0
    try:
        for k in range(max_steps):
            if execution.needs_chunk:
                obs = rig.observe(images=policy.needs_images)
                chunk = np.asarray(policy.act(obs), dtype=float)
                if chunk.ndim != 2 or chunk.shape[1] != rig.dim or len(chunk) == 0:
                    raise ConfigError(
                        f"policy {policy.name} returned a chunk of shape {chunk.shape}, want (K, 56)"
                    )
                execution.add(chunk)
            report = rig.command(execution.pop())
            rig.step()
            if writer is not None:
                writer.write(rig)
            log["t"].append(rig.data.time)
            log["state"].append(rig.measured_joints())
            log["action"].append(report.target)
            log["stages"].append([rig.tracker.reached[s] for s in rig.tracker.stages])
            # the task's objects (xyz + wxyz each): where a cup was dropped is read from here
            poses = rig.object_poses()
            log["objects"].append(np.concatenate([poses[n] for n in object_names]) if poses else [])
            for name, value in rig.task_measures().items():
                measures.setdefault(name, []).append(value)
            if not rig.tracker.holding:
                success_since = None
            elif success_since is None:
                success_since = k
            if success_since is not None and k - success_since >= settle:
                break
            if policy.done() and execution.needs_chunk and success_since is None:
                break
    finally:
        if writer is not None:
            writer.close()
    final = rig.task_status() if rig.task else None
    # success is judged at the end of the trial: a stack that was knocked over does not count
    success = bool(rig.tracker.success and (final is None or final.success))
    reached = dict(rig.tracker.reached)
    if log_path is not None:
        log_path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(log_path, **{key: np.asarray(v) for key, v in log.items()},
                            stage_names=np.array(rig.tracker.stages),
                            object_names=np.array(object_names, dtype=str))  # fmt: skip
    return TrialResult(
        trial=-1,
        measures=_summarize(measures, np.asarray(log["action"])),
        seed=seed,
        success=success,
        stages=reached,
        progress=rig.tracker.progress,
        steps=k + 1,
        sim_seconds=(k + 1) / rig.fps,
        wall_seconds=time.perf_counter() - wall0,
        timing=policy.timing(),
        notes=policy.trial_notes(),
        video=str(video_path) if video_path is not None else None,
    )


def _summarize(measures: dict[str, list[float]], actions: np.ndarray) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, values in measures.items():
        v = np.asarray(values)
        out |= {f"{name}_min": float(v.min()), f"{name}_max": float(v.max()), f"{name}_final": float(v[-1])}
    if len(actions) > 1:
        step = np.abs(np.diff(actions, axis=0))  # (T-1, 56)
        for side in ("left", "right"):
            out[f"{side}_arm_target_step_rad"] = float(step[:, ARM_SLICES[side]].mean())
            out[f"{side}_hand_target_step_rad"] = float(step[:, HAND_SLICES[side]].mean())
    return out


def evaluate(
    make_policy,
    out: str | Path,
    config: EvalConfig | None = None,
    seeds: list[int] | None = None,
    log=print,
) -> EvalReport:
    """Roll out ``make_policy(rig)`` for ``config.trials`` trials; write the report under ``out``."""
    config = config or EvalConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    size = (config.image_size, config.image_size)
    results: list[TrialResult] = []
    with SimRig(SimRigConfig(fps=config.fps, task=config.task, image_size=size, render=False)) as rig:
        policy = make_policy(rig)
        try:
            trial_seeds = seeds if seeds is not None else [config.seed + i for i in range(config.trials)]
            for i, seed in enumerate(trial_seeds[: config.trials]):
                video = out / "videos" / f"trial_{i:03d}.mp4" if i < config.video_trials else None
                res = rollout(rig, policy, seed, config, video, out / "trials" / f"trial_{i:03d}.npz")
                res.trial = i
                results.append(res)
                stages = " ".join(f"{s}={'Y' if v else '-'}" for s, v in res.stages.items())
                log(
                    f"[eval] trial {i + 1}/{len(trial_seeds[: config.trials])} seed {seed}: "
                    f"{'success' if res.success else 'failure'}  {stages}  "
                    f"{res.sim_seconds:.1f} s sim, {res.wall_seconds:.1f} s wall"
                )
            report = EvalReport(
                policy=policy.name,
                task=config.task,
                instruction=rig.task.instruction if rig.task else "",
                stages=tuple(rig.tracker.stages),
                config=asdict(config),
                trials=results,
                machine=summary(),
            )
        finally:
            policy.close()
    (out / "report.json").write_text(json.dumps(report.to_json(), indent=2))
    (out / "tables.md").write_text(report.format_tables() + "\n")
    return report


class _VideoWriter:
    """Head camera and right wrist camera side by side, one frame per control step (MPEG-4)."""

    def __init__(self, path: Path, fps: float):
        self.path, self.fps = path, fps
        self._w = None

    def write(self, rig: SimRig) -> None:
        import cv2

        cams = [c for c in ("head", "right_wrist") if c in rig.camera_names] or list(rig.camera_names[:1])
        frame = np.concatenate([rig.render(c) for c in cams], axis=1)
        if self._w is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            h, w = frame.shape[:2]
            self._w = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._w.isOpened():
                raise HarnessError(f"cannot open a video writer for {self.path}")
        self._w.write(np.ascontiguousarray(frame[:, :, ::-1]))

    def close(self) -> None:
        if self._w is not None:
            self._w.release()
            self._w = None
