"""What a simulated task is: objects added to the rig scene, a seeded reset, and progress from state.

Progress stages follow the paper's table (P1, P2, ...). :meth:`Task.evaluate` reads the *instantaneous*
state; :class:`ProgressTracker` latches stages over an episode, as the paper's PSR counts a stage once
it has been reached.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class TaskStatus:
    """Which stages hold right now, and whether the task counts as done."""

    stages: dict[str, bool]  # stage name -> reached in this state, in the task's stage order
    success: bool


class Task(abc.ABC):
    """A simulated task. Subclasses set ``name``, ``instruction`` and ``stages``."""

    name: str = ""
    instruction: str = ""  # the language instruction given to the policy
    stages: tuple[str, ...] = ()  # progress stages P1, P2, ... in order

    @abc.abstractmethod
    def build(self, spec: mujoco.MjSpec) -> None:
        """Add the task's objects to the rig scene before it is compiled."""

    def bind(self, model: mujoco.MjModel) -> None:  # noqa: B027  (optional hook)
        """Look up ids in the compiled model; called once after compilation."""

    @abc.abstractmethod
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Place the objects at a seeded random initial condition (data is then mj_forward'ed)."""

    @abc.abstractmethod
    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> TaskStatus:
        """Stages and success computed from the simulator state (needs an up-to-date mj_forward)."""

    def measures(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """Continuous quantities behind the stages (how high, how far off), so a failed trial says how
        close it came; none by default."""
        return {}


class ProgressTracker:
    """Latches a task's stages over one episode; a stage counts only after all earlier ones."""

    def __init__(self, stages: tuple[str, ...]):
        self.stages = stages
        self.reached = dict.fromkeys(stages, False)
        self.success = False  # latched: the task succeeded at some step
        self.holding = False  # the latest status is a success (not latched)

    def reset(self) -> None:
        self.reached = dict.fromkeys(self.stages, False)
        self.success = False
        self.holding = False

    def update(self, status: TaskStatus) -> dict[str, bool]:
        for i, stage in enumerate(self.stages):
            earlier = all(self.reached[s] for s in self.stages[:i])
            if status.stages.get(stage, False) and earlier:
                self.reached[stage] = True
        self.success = self.success or status.success
        self.holding = bool(status.success)
        return dict(self.reached)

    @property
    def progress(self) -> float:
        """Fraction of stages reached (the per-trial term of PSR)."""
        return sum(self.reached.values()) / max(len(self.stages), 1)
