"""What ``lima eval`` can roll out, behind one small interface.

Every policy under evaluation answers ``reset(seed, instruction)`` and ``act(observation) -> (K, 56)``
(a chunk of absolute joint targets; the evaluator executes a prefix of it, then asks again), and says
whether it needs camera images (so the evaluator renders only when it must) and whether it is done.

- :class:`LimaEvalPolicy`: a trained LiMA run through :class:`~lima.policy.Policy` and its asynchronous
  runtime; reports the paper's amortized inference time.
- :class:`ScriptedEvalPolicy`: the task's scripted expert operating through the teleop path
  (expert -> operator state -> retargeter), the demonstrator itself — the upper reference.
- :class:`ReplayEvalPolicy`: recorded episodes' actions played open loop on their own seeds, which
  shows how repeatable the simulation is (a recorded success should replay as a success).
- LeRobot baselines plug in through :mod:`workflows.lerobot_baseline`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robots.errors import ConfigError
from robots.sim_rig import SimRig
from workflows.eval_policy import EvalPolicy


class _TrainedRunPolicy(EvalPolicy):
    """A ``lima train`` run's policy (``self.policy``: ``reset / act / close``) behind this interface.

    For a run with an object read-out (``object_aux``), ``oracle`` is the simulated rig whose task
    objects' true positions the model gets at every call in place of its read-out's placing. That is
    not a policy to deploy: it measures how much of the closed-loop error is perception, on the same
    trained model. ``hold``: the objects (indices in the recorded order) whose first placing of a trial
    is kept for the trial (``hold_objects``, :mod:`lima.held_objects`)."""

    policy: Any
    oracle: SimRig | None = None

    def _adopt(self, run: Path, policy, name: str, oracle: SimRig | None = None, hold=()) -> None:
        if (oracle is not None or hold) and not getattr(policy.config, "object_dims", 0):
            policy.close()
            raise ConfigError(f"{run}: the oracle and hold replace an object read-out, and this run has none")
        policy.hold_objects = tuple(hold)
        how = " (true object positions)" if oracle else (f" (objects {list(hold)} held)" if hold else "")
        self.run, self.policy, self.name, self.oracle = run, policy, name + how, oracle
        self.cameras = policy.cameras
        self.chunk = policy.config.chunk

    @property
    def needs_images(self) -> bool:
        """False for a run handed the true positions that reads the views only through its read-out
        (``RegressionPolicy.blind_with_objects``): the evaluator then renders nothing, and the chunks
        are the same as with the images."""
        return not (self.oracle is not None and getattr(self.policy, "blind_with_objects", False))

    def reset(self, seed: int, instruction: str) -> None:
        self.policy.reset(instruction, seed=seed)

    def act(self, observation) -> np.ndarray:
        if self.oracle is None:
            return self.policy.act(observation)
        poses = self.oracle.object_poses()  # the order the recorder writes /frames/object_poses in
        return self.policy.act(observation, objects=np.concatenate([p[:3] for p in poses.values()]))

    def close(self) -> None:
        self.policy.close()


class LimaEvalPolicy(_TrainedRunPolicy):
    """A trained LiMA run (a folder written by ``lima train``)."""

    def __init__(
        self,
        run: str | Path,
        blend_steps: int = 4,
        sampling_noise: float | None = None,
        asynchronous: bool | None = None,
        oracle: SimRig | None = None,
        hold: tuple[int, ...] = (),
    ):
        from lima.policy import Policy

        run = Path(run)
        policy = Policy.load(
            run, blend_steps=blend_steps, sampling_noise=sampling_noise, asynchronous=asynchronous
        )
        overrides = [f"sampling_noise={sampling_noise:g}"] if sampling_noise is not None else []
        overrides += [] if asynchronous is None else [f"asynchronous={asynchronous}"]
        name = f"lima:{run.name}" + (f" ({', '.join(overrides)})" if overrides else "")
        self._adopt(run, policy, name, oracle, hold)

    def timing(self) -> dict[str, float]:
        st = self.policy.runtime.stats
        dt = self.policy.config.delta_t if self.policy.asynchronous else 1  # sync: a Dreamer run per call
        out = {"amortized_s": st.amortized_latency_s(dt), "chunks": float(st.refiner_calls),
               # Refiner calls whose intent was older than the run was trained on (clipped to that age)
               "intent_lag_clipped": float(self.policy.lag_clipped),
               # chunks taken without the crossfade (no time stamps to place the previous chunk)
               "blend_skipped": float(self.policy.blend_skipped)}  # fmt: skip
        if st.dreamer_s:
            out["dreamer_s"] = float(np.mean(st.dreamer_s))
        if st.refiner_s:
            out["refiner_s"] = float(np.mean(st.refiner_s))
        return out


class RegressionEvalPolicy(_TrainedRunPolicy):
    """A trained regression-baseline run (``lima train --preset regression``); ``oracle`` and ``hold``
    as for every trained run (:class:`_TrainedRunPolicy`)."""

    def __init__(self, run: str | Path, oracle: SimRig | None = None, hold: tuple[int, ...] = ()):
        from lima.policy import load_policy

        run = Path(run)
        self._adopt(run, load_policy(run), f"regression:{run.name}", oracle, hold)

    def timing(self) -> dict[str, float]:
        s = self.policy.inference_s
        return {"inference_s": float(np.mean(s)), "chunks": float(len(s))} if s else {}


class ScriptedEvalPolicy(EvalPolicy):
    """The task's scripted expert, through the operator state and the retargeter, one step per call."""

    needs_images = False

    def __init__(self, rig: SimRig, task: str, disturbances=None, profile=None, takeover: bool = False):
        """``takeover``: each ``reset`` hands the expert the robot as it is, mid-task
        (:class:`~teleop.experts.expert.TaskExpert`'s ``takeover``), not at a trial's start."""
        from retarget.profile import CalibrationProfile
        from teleop.experts import expert_tasks

        if task not in expert_tasks():
            raise ConfigError(f"no scripted expert for task {task!r}; experts exist for {expert_tasks()}")
        self.rig, self.task = rig, task
        self.disturbances = disturbances
        self.profile = profile or CalibrationProfile.default("scripted")
        self.name = "scripted" if disturbances is None else "scripted+disturbances"
        self.takeover = takeover
        self._expert = None

    def reset(self, seed: int, instruction: str) -> None:
        from retarget.retargeter import RetargetConfig, Retargeter
        from teleop.experts import ExpertOperator, make_expert

        self._expert = make_expert(
            self.task, self.rig, profile=self.profile, disturbances=self.disturbances, seed=seed,
            takeover=self.takeover,
        )  # fmt: skip
        self.source = ExpertOperator(self._expert)
        self.retargeter = Retargeter(self.profile, RetargetConfig(fps=self.rig.fps))
        self.retargeter.reset(self.rig.target)
        self._k = 0
        self._period_ns = round(1e9 / self.rig.fps)
        self.compute_s: list[float] = []

    def act(self, observation) -> np.ndarray:
        t_ns = self._k * self._period_ns
        self.source.advance_to(t_ns, 0)
        result = self.retargeter.step(self.source.latest(t_ns), now_ns=t_ns)
        self.compute_s.append(result.compute_s)
        self._k += 1
        return result.command[None]

    def done(self) -> bool:
        return self._expert is not None and self._expert.finished

    def timing(self) -> dict[str, float]:
        return {"retarget_s": float(np.median(self.compute_s))} if self.compute_s else {}

    def trial_notes(self) -> list[str]:
        return list(self._expert.notes) if self._expert is not None else []

    def takeover_cue(self) -> str | None:
        """The task expert's cue in the rig's state now (``TaskExpert.takeover_cue``), or None."""
        from teleop.experts import expert_class

        return expert_class(self.task).takeover_cue(self.rig)


class ReplayEvalPolicy(EvalPolicy):
    """Recorded actions, open loop: trial ``i`` replays the ``i``-th episode of a folder on its seed."""

    needs_images = False

    def __init__(self, folder: str | Path):
        from recorder.episode_file import load_episode

        self.folder = Path(folder)
        paths = sorted(self.folder.glob("episode_*.h5"))
        if not paths:
            raise ConfigError(f"replay: no finished episode files (episode_*.h5) in {self.folder}")
        self.episodes = []
        for p in paths:
            ep = load_episode(p, images=False, aligned=False)  # every command, in the order sent
            seed = int(ep["attrs"].get("seed", -1))
            if seed < 0:
                raise ConfigError(f"replay: {p.name} has no task seed, so its scene cannot be rebuilt")
            sent = ep["action"] + ep["command_noise"] if "command_noise" in ep else ep["action"]  # DART
            self.episodes.append((p.name, seed, sent, str(ep["attrs"].get("task", ""))))
        self.name = f"replay:{self.folder.name}"
        self._actions: np.ndarray | None = None

    @property
    def seeds(self) -> list[int]:
        return [seed for _, seed, _, _ in self.episodes]

    def reset(self, seed: int, instruction: str) -> None:
        match = [e for e in self.episodes if e[1] == seed]
        if not match:
            raise ConfigError(f"replay: no episode in {self.folder} was recorded with seed {seed}")
        self._actions, self._i = match[0][2], 0

    def act(self, observation) -> np.ndarray:
        assert self._actions is not None
        i = min(self._i, len(self._actions) - 1)  # past the end: hold the last action
        self._i += 1
        return self._actions[i : i + 1]

    def done(self) -> bool:
        return self._actions is not None and self._i >= len(self._actions)


@dataclass
class PolicyChoice:
    """What ``--policy`` named: how to build it on the rig, and what the rig must provide."""

    make: Callable[[SimRig], EvalPolicy]
    seeds: list[int] | None = None  # fixed trial seeds (replays), else seed + i
    image_size: int | None = None  # the camera resolution it was trained on, if it has one


def choose_policy(spec: str, task: str, disturbances=None, **lima_options) -> PolicyChoice:
    """``RUN`` (a ``lima train`` folder) | ``scripted`` | ``replay:DIR`` | ``lerobot:RUN``.
    ``lima_options`` (``sampling_noise``, ``asynchronous``) go to :class:`LimaEvalPolicy` and are an
    error for the other kinds."""
    given = {k: v for k, v in lima_options.items() if v is not None}
    if given and (spec == "scripted" or spec.startswith(("replay:", "lerobot:"))):
        raise ConfigError(f"{sorted(given)} apply to LiMA runs only, not to --policy {spec!r}")
    if spec == "scripted":
        return PolicyChoice(lambda rig: ScriptedEvalPolicy(rig, task, disturbances))
    if spec.startswith("replay:"):
        replay = ReplayEvalPolicy(spec.split(":", 1)[1])
        tasks = {t for *_, t in replay.episodes}
        if tasks != {task}:
            raise ConfigError(f"replay: the episodes are of task(s) {sorted(tasks)}, not {task!r}")
        return PolicyChoice(lambda rig: replay, seeds=replay.seeds)
    if spec.startswith("lerobot:"):
        from workflows.lerobot_baseline import LeRobotEvalPolicy, trained_image_size

        run = spec.split(":", 1)[1]
        return PolicyChoice(
            lambda rig: LeRobotEvalPolicy(run, camera_names=rig.camera_names),
            image_size=trained_image_size(run),
        )
    run = Path(spec)
    config = run / "checkpoints" / "last" / "config.json"
    if not config.is_file():
        config = run / "config.json"  # a checkpoint folder itself
    if not config.is_file():
        raise ConfigError(
            f"--policy {spec!r} is none of 'scripted', 'replay:DIR', 'lerobot:RUN' or a lima train run folder"
        )
    saved = json.loads(config.read_text())
    size = int(saved["image_size"])
    if saved.get("model") == "regression":
        if given:
            raise ConfigError(f"{sorted(given)} apply to LiMA runs only, not to the regression head {spec!r}")
        return PolicyChoice(lambda rig: RegressionEvalPolicy(run), image_size=size)
    return PolicyChoice(lambda rig: LimaEvalPolicy(run, **given), image_size=size)
