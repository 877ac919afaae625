"""Corrections recorded where a policy goes wrong: the policy drives, then the expert takes over.

Behaviour cloning from a steady expert sees only the expert's own states; a policy that is a little off
(a grasp 1 cm off the expert's spot) is in states no demonstration covers and drifts further
(``benchmarks/results/lima_recipe.md``). The remedy is DAgger's (Ross et al., 2011) in its
human-gated form (HG-DAgger, Kelly et al., 2019): let the policy act, hand the rig to the expert
mid-task, and train on what the expert does from there.

Each episode: reset the simulated rig on its seed; the policy drives (closed loop, the evaluator's chunk
execution) for a duration drawn per episode; then the task's scripted expert takes the robot over as it
is (:class:`~teleop.experts.expert.TaskExpert`'s ``takeover``: it anchors on the current wrist pose and
hand shape, and skips a grasp already made) and finishes the task through the teleop path, as in a
demonstration. Every frame is recorded like a demonstration's, and the episode's ``labels_from_frame``
marks the takeover: the training reader takes items only from there (the earlier frames' actions are
the policy's own), and the LeRobot export starts there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from recorder.episode_writer import EpisodeWriter
from robots.errors import ConfigError
from robots.sim_rig import SimRig, SimRigConfig
from workflows.chunk_execution import ChunkExecution
from workflows.eval_policies import ScriptedEvalPolicy
from workflows.eval_policy import EvalPolicy


@dataclass(frozen=True)
class TakeoverConfig:
    task: str = "stack_cup"  # a task whose scripted expert can take over mid-task
    episodes: int = 10  # corrections to record
    seed: int = 5000  # episode i runs on seed + i (keep it apart from the demonstrations' and the eval's)
    policy_seconds: tuple[float, float] = (3.0, 9.0)  # the policy drives for a uniform draw from this range
    max_seconds: float = 40.0  # longest episode, policy and expert together, s
    execute_steps: int = 8  # policy actions executed per chunk before it is asked again (as evaluated)
    ensemble: float | None = None  # temporal ensembling of the policy's chunks (EvalConfig.ensemble)
    image_size: int = 128  # square camera images, as the demonstrations were recorded
    fps: float = 30.0  # control and camera rate, Hz
    disturbances: object | None = field(default=None, compare=False)  # the expert's Disturbances, or None
    # take over as soon as the expert's cue (TaskExpert.takeover_cue: a state a policy stays stuck in)
    # has held this long, if that comes before the drawn time; None: always at the drawn time
    cue_seconds: float | None = None

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"episodes must be >= 1, got {self.episodes}")
        lo, hi = self.policy_seconds
        if not 0 <= lo <= hi:
            raise ConfigError(f"policy_seconds must be a range 0 <= lo <= hi, got {self.policy_seconds}")
        if not hi < self.max_seconds:
            raise ConfigError(
                f"policy_seconds {self.policy_seconds} leave the expert no time within "
                f"max_seconds {self.max_seconds}"
            )
        ChunkExecution(self.execute_steps, self.ensemble)  # names a bad execute_steps or ensemble
        if self.cue_seconds is not None and not self.cue_seconds > 0:
            raise ConfigError(f"cue_seconds must be > 0 (or None: no cue), got {self.cue_seconds}")


@dataclass
class TakeoverResult:
    path: Path
    seed: int
    takeover_frame: int  # the first frame the expert drove (the episode's labels_from_frame)
    frames: int
    success: bool
    expert_finished: bool  # the expert's plan ran to its end within max_seconds
    notes: list[str]  # what the expert decided (a grasp taken over, re-grasps, corrections)
    # the task already succeeded when the expert took over: its frames correct nothing (the Stack Cup
    # expert then reaches for a cup already stacked), and DAgger should not train on them
    done_before_takeover: bool = False
    cue: str = ""  # the expert's cue it took over on, before the drawn time ("" = at the drawn time)


def record_takeovers(
    make_policy: Callable[[SimRig], EvalPolicy],
    out: str | Path,
    config: TakeoverConfig | None = None,
    log: Callable[[str], None] = print,
) -> list[TakeoverResult]:
    """Record ``config.episodes`` corrections into ``out`` (episode files, as ``lima-teleop record``)."""
    from teleop.experts import expert_cue_tasks, expert_takeover_tasks
    from teleop.recording import episode_meta

    config = config or TakeoverConfig()
    if config.task not in expert_takeover_tasks():
        raise ConfigError(
            f"no scripted expert can take over task {config.task!r} mid-task; "
            f"those that can: {expert_takeover_tasks()}"
        )
    if config.cue_seconds is not None and config.task not in expert_cue_tasks():
        raise ConfigError(
            f"the expert for task {config.task!r} has no takeover cue; those with one: {expert_cue_tasks()}"
        )
    size = (config.image_size, config.image_size)
    results: list[TakeoverResult] = []
    with SimRig(SimRigConfig(fps=config.fps, task=config.task, image_size=size, render=True)) as rig:
        policy = make_policy(rig)
        expert = ScriptedEvalPolicy(rig, config.task, disturbances=config.disturbances, takeover=True)
        meta = episode_meta(rig, f"takeover:{policy.name}", expert.profile)
        instruction = rig.task.instruction if rig.task else ""
        try:
            for i in range(config.episodes):
                seed = config.seed + i
                rng = np.random.default_rng(seed)
                k_takeover = round(rng.uniform(*config.policy_seconds) * rig.fps)
                obs = rig.reset(seed)
                policy.reset(seed, instruction)
                writer = EpisodeWriter(
                    out, dataclasses.replace(meta, seed=seed, labels_from_frame=k_takeover)
                )
                k, k_takeover, done_before, cue = _drive(rig, obs, policy, expert, writer, config, k_takeover,
                                                         seed, instruction)  # fmt: skip
                outcome = rig.task_outcome()
                path = writer.finish(
                    success=outcome.success,
                    stages=outcome.stages,
                    counts={"rejected_commands": rig.filter.counts["rejected"]},
                    labels_from_frame=k_takeover if cue else None,  # a cue moved the takeover earlier
                )
                res = TakeoverResult(
                    path, seed, k_takeover, k + 1, outcome.success,
                    expert_finished=expert.done(), notes=expert.trial_notes(),
                    done_before_takeover=done_before, cue=cue,
                )  # fmt: skip
                results.append(res)
                log(
                    f"[takeover] {path.name}: seed {seed}, the expert took over at "
                    f"{k_takeover / rig.fps:.1f} s"
                    + (f" ({cue})" if cue else "")
                    + f", {res.frames} frames, success={res.success}"
                    + (", the policy had already finished the task" if done_before else "")
                    + (f"  ({'; '.join(res.notes)})" if res.notes else "")
                )
        finally:
            policy.close()
    return results


def _drive(rig, obs, policy, expert, writer, config: TakeoverConfig, k_takeover: int, seed: int,
           instruction: str) -> tuple[int, int, bool, str]:  # fmt: skip
    """One episode: the policy's chunks until step ``k_takeover`` (or until the expert's cue has held
    ``config.cue_seconds``), then the expert until it is done (or the time is up); every frame recorded.
    Returns the last step's index, the takeover's step, whether the task had already succeeded then,
    and the cue taken over on ("" = none). The episode is discarded if anything raises."""
    max_steps = round(config.max_seconds * rig.fps)
    period_ns = round(1e9 / rig.fps)
    cue_steps = None if config.cue_seconds is None else max(1, round(config.cue_seconds * rig.fps))
    execution = ChunkExecution(config.execute_steps, config.ensemble)
    k, done_before, cue, cued_for = 0, False, "", 0
    driving = True  # the policy has the robot
    try:
        for k in range(max_steps):
            if driving and cue_steps is not None:
                seen = expert.takeover_cue()
                cued_for = cued_for + 1 if seen else 0
                if cued_for >= cue_steps and k < k_takeover:
                    k_takeover, cue = k, seen or ""
            if driving and k < k_takeover:
                if execution.needs_chunk:
                    execution.add(policy.act(obs))
                action = execution.pop()
            else:
                if driving:
                    driving = False
                    done_before = rig.task_status().success
                    expert.reset(seed, instruction)  # the robot as the policy left it
                action = expert.act(obs)[0]
            # frame k: the observation the action was chosen on, and that action
            writer.add_frame(obs, action, t_ns=k * period_ns, object_poses=rig.object_poses())
            rig.command(action)
            rig.step()
            obs = rig.observe()
            if not driving and expert.done():
                break
    except BaseException:
        writer.discard()
        raise
    return k, k_takeover, done_before, cue
