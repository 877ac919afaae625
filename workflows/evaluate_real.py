"""``lima eval --rig real``: closed-loop trials on the lab's rig, judged by the operator.

The real rig has no simulator to read success from, so after each trial the operator says which
progress stages were reached and whether the task succeeded (a :data:`Judge`; the default asks on the
terminal). Stages latch in order exactly as in simulation (a stage counts only after all earlier ones),
so SR, PSR and the per-stage rates mean the same in both reports. Ctrl-C ends the running trial early
(the rig holds its last target); a safety stop ends it and is noted. Everything else — chunk execution,
the asynchronous runtime, the report files — is the simulated evaluator's.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from robots.errors import ConfigError
from robots.rig import Rig
from robots.tasks import ProgressTracker, TaskStatus, make_task
from workflows.chunk_execution import ChunkExecution
from workflows.eval_policy import EvalPolicy
from workflows.evaluate import EvalConfig, EvalReport, TrialResult
from workflows.machine import summary

Judge = Callable[
    [int, tuple[str, ...]], tuple[dict[str, bool], bool]
]  # (trial, stages) -> (reached, success)


def ask_operator(trial: int, stages: tuple[str, ...]) -> tuple[dict[str, bool], bool]:
    """Ask on the terminal which stages the trial reached and whether it succeeded."""

    def yes(question: str) -> bool:
        while True:
            a = input(f"  trial {trial}: {question} [y/n] ").strip().lower()
            if a in ("y", "yes", "n", "no"):
                return a.startswith("y")

    reached = {s: yes(f"stage {s!r} reached?") for s in stages}
    return reached, yes("task succeeded?")


def rollout_on_rig(
    rig: Rig,
    policy: EvalPolicy,
    trial: int,
    config: EvalConfig,
    stages: tuple[str, ...],
    instruction: str,
    judge: Judge,
    log_path: Path | None = None,
) -> TrialResult:
    wall0 = time.perf_counter()
    rig.hold("the policy is warming up")  # its first call may take seconds; the arms wait held
    obs = rig.reset()
    policy.reset(trial, instruction)
    notes: list[str] = []
    execution = ChunkExecution(config.execute_steps, config.ensemble)
    actions, states = [], []
    steps = 0
    first = True
    try:
        for _ in range(round(config.max_seconds * rig.fps)):
            if execution.needs_chunk:
                obs = rig.observe()
                states.append(obs.q)
                chunk = np.asarray(policy.act(obs), dtype=float)
                if first:  # computed while held, from where the rig still is
                    rig.resume()
                    first = False
                if chunk.ndim != 2 or chunk.shape[1] != rig.dim or len(chunk) == 0:
                    raise ConfigError(
                        f"policy {policy.name} returned a chunk of shape {chunk.shape}, want (K, 56)"
                    )
                execution.add(chunk)
            actions.append(rig.command(execution.pop()).target)
            rig.step()
            steps += 1
    except KeyboardInterrupt:
        notes.append(f"stopped by the operator after {steps} steps")
    except Exception as exc:  # a safety stop or a device fault ends the trial; the report says why
        if type(exc).__name__ not in ("SafetyStopError", "DeviceError", "HandFaultError"):
            raise
        notes.append(f"{type(exc).__name__}: {exc}")
    finally:
        rig.hold("waiting for the operator's verdict")  # however the trial ended: no deadman stop
    reached_now, success = judge(trial, stages)
    unknown = set(reached_now) - set(stages)
    if unknown:
        raise ConfigError(f"the judge named stages {sorted(unknown)}; the task's stages are {list(stages)}")
    tracker = ProgressTracker(stages)
    tracker.update(TaskStatus({s: bool(reached_now.get(s, False)) for s in stages}, bool(success)))
    if log_path is not None:
        log_path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(log_path, action=np.asarray(actions), state_at_chunk=np.asarray(states))
    return TrialResult(
        trial=trial,
        seed=trial,
        success=bool(tracker.success),
        stages=dict(tracker.reached),
        progress=tracker.progress,
        steps=steps,
        sim_seconds=steps / rig.fps,  # control time on the rig's clock
        wall_seconds=time.perf_counter() - wall0,
        timing=policy.timing(),
        notes=notes + policy.trial_notes(),
    )


def evaluate_on_rig(
    rig: Rig,
    make_policy: Callable[[Rig], EvalPolicy],
    out: str | Path,
    config: EvalConfig,
    judge: Judge = ask_operator,
    log=print,
) -> EvalReport:
    """``config.trials`` operator-judged trials of ``config.task`` on ``rig``; the report goes to ``out``."""
    # held while the policy loads (a checkpoint can take seconds): an unheld arm left without targets
    # would reach its deadman and stop before the first trial
    rig.hold("loading the policy")
    task = make_task(config.task)  # the stage names and the instruction; no simulation is built
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    policy = make_policy(rig)
    results = []
    try:
        for i in range(config.trials):
            log(f"[eval] trial {i + 1}/{config.trials} on the real rig: {task.instruction}  (Ctrl-C ends it)")
            res = rollout_on_rig(rig, policy, i, config, task.stages, task.instruction, judge,
                                 out / "trials" / f"trial_{i:03d}.npz")  # fmt: skip
            results.append(res)
            log(f"[eval] trial {i + 1}: {'success' if res.success else 'failure'} {res.stages} {res.notes}")
    finally:
        policy.close()
    report = EvalReport(policy.name, config.task, task.instruction, task.stages,
                        {**asdict(config), "rig": "real"}, results, machine=summary())  # fmt: skip
    (out / "report.json").write_text(json.dumps(report.to_json(), indent=2))
    (out / "tables.md").write_text(report.format_tables() + "\n")
    return report
