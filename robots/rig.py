"""The hardware-neutral rig interface. ``SimRig`` implements it on MuJoCo; ``RealRig`` on the lab's
UR5s, SharpaWave hands and RealSense cameras. Everything above ``robots/`` talks to a :class:`Rig`.

Control model: the caller sets 56 absolute joint targets with :meth:`Rig.command` once per control
period (``1 / fps``) and calls :meth:`Rig.step` to let that period pass (the simulation integrates; the
real rig waits for its next tick). The rig interpolates between successive targets at its own servo
rate. Targets are clamped to the joint limits and rate-limited to the joints' rated velocities; what
was clamped is reported, never silently dropped. Malformed targets (wrong shape, NaN/inf) raise
:class:`~robots.errors.CommandError` and the rig keeps holding its previous target.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from robots.errors import CommandError, ConfigError
from robots.layout import DIM, JOINT_NAMES, JointLimits, as_vector
from robots.rig_description import RigDescription


@dataclass
class Observation:
    """One synchronized snapshot of the rig. Time stamps are ``time.monotonic_ns()`` of this host."""

    t_ns: int  # when the joint state was read
    q: np.ndarray  # (56,) joint positions, rad, in the 56-vector layout
    qd: np.ndarray  # (56,) joint velocities, rad/s
    # camera name -> (H, W, 3) uint8 RGB; a mapping that may still be rendering (SimRig's render pool:
    # reading an image waits for it)
    images: Mapping[str, np.ndarray]
    image_t_ns: dict[str, int]  # camera name -> capture time stamp
    pose_base_wrist: dict[str, np.ndarray]  # side -> (7,) wrist pose in the rig base frame (xyz, wxyz)
    p_wrist_fingertips: dict[str, np.ndarray]  # side -> (5, 3) fingertips (thumb..pinky) in the wrist frame
    sim_time: float | None = None  # simulated seconds since reset (None on hardware)
    target: np.ndarray | None = None  # (56,) the joint target in force when observed


@dataclass
class CommandReport:
    """What the rig did with one command."""

    target: np.ndarray  # (56,) the target actually applied
    clamped: np.ndarray  # (56,) bool, True where the request was outside the joint limits
    rate_limited: np.ndarray  # (56,) bool, True where the step exceeded the rate limit

    @property
    def n_clamped(self) -> int:
        return int(self.clamped.sum())

    @property
    def n_rate_limited(self) -> int:
        return int(self.rate_limited.sum())


@dataclass
class CommandFilter:
    """Clamps targets to joint limits and limits each step to ``velocity_scale * v_max * period``."""

    limits: JointLimits
    period: float  # control period, s
    velocity_scale: float = 1.0  # fraction of the rated joint velocity allowed
    counts: dict[str, int] = field(default_factory=lambda: {"clamped": 0, "rate_limited": 0, "rejected": 0})

    def __post_init__(self) -> None:
        if not self.period > 0:
            raise ConfigError(f"period must be > 0, got {self.period}")
        if not 0 < self.velocity_scale <= 1:
            raise ConfigError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")

    def apply(self, requested: np.ndarray, previous: np.ndarray) -> CommandReport:
        try:
            req = as_vector(requested, "rig command")
        except CommandError:
            self.counts["rejected"] += 1
            raise
        clipped = self.limits.clip(req)
        clamped = clipped != req
        max_step = self.limits.velocity * self.velocity_scale * self.period
        delta = clipped - previous
        limited = np.abs(delta) > max_step + 1e-12
        target = previous + np.clip(delta, -max_step, max_step)
        self.counts["clamped"] += int(clamped.any())
        self.counts["rate_limited"] += int(limited.any())
        return CommandReport(target, clamped, limited)


class TaskOutcome(NamedTuple):
    """How an episode went, where the rig itself can tell (a simulated task's tracker)."""

    success: bool
    stages: dict[str, bool]  # progress stage -> reached


class Rig(abc.ABC):
    """A bimanual UR5 + SharpaWave rig with three RGB cameras."""

    fps: float
    camera_names: tuple[str, ...]
    filter: CommandFilter  # every command passes it; its counts go into each episode
    description: RigDescription  # geometry: what the dashboard draws and forward kinematics use
    # observations carry the devices' own clocks (camera time stamps and frame numbers, controller
    # times) beside the host's, and episodes record them
    records_device_clocks: bool = False
    joint_names: tuple[str, ...] = JOINT_NAMES
    dim: int = DIM

    @property
    def period(self) -> float:
        return 1.0 / self.fps

    @abc.abstractmethod
    def reset(self, seed: int | None = None) -> Observation:
        """Bring the rig (and, in simulation, the task) to its initial state; return the first observation."""

    @abc.abstractmethod
    def observe(self) -> Observation:
        """The latest synchronized state and images."""

    @abc.abstractmethod
    def command(self, targets: np.ndarray) -> CommandReport:
        """Set 56 absolute joint-position targets for the next control period."""

    @abc.abstractmethod
    def step(self) -> None:
        """Let one control period pass while the servos track the current target."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release renderers, connections and devices. Safe to call twice."""

    def hold(self, reason: str, by: str = "session") -> None:  # noqa: B027 (no-op unless hardware)
        """Keep every joint where it is, on purpose, until ``by`` resumes (between episodes, while an
        operator answers a prompt, while the link is silent). A simulation does not move unless
        stepped, so only hardware needs it."""

    def resume(self, by: str = "session") -> None:  # noqa: B027 (no-op unless hardware)
        """End ``by``'s hold; the rig moves again once no holder remains."""

    def stop(self, reason: str) -> None:  # noqa: B027 (no-op unless hardware)
        """Decelerate and latch until re-armed (hardware); a simulation has nothing to stop."""

    def drain_servo_samples(self) -> dict[str, list[tuple[int, float, np.ndarray]]]:
        """Each arm's servo ticks since the last call: (host ns, controller clock s, measured q (6,)).
        Only hardware has a servo rate of its own; the simulation has none."""
        return {}

    def describe(self) -> dict[str, Any]:
        """What an episode file says about the rig that recorded it (its ``rig`` attribute): JSON-able,
        with ``kind`` first. Each rig says what a later reader needs to trust or reproduce the data."""
        return {"kind": type(self).__name__}

    @property
    def task_name(self) -> str | None:
        """The task the rig itself sets up (a simulated scene), or None: on hardware the operator says."""
        return None

    @property
    def task_instruction(self) -> str:
        return ""

    def task_outcome(self) -> TaskOutcome | None:
        """Success and progress stages so far, or None where the rig cannot judge them (on hardware the
        operator does: keep as success or failure)."""
        return None

    def object_poses(self) -> dict[str, np.ndarray]:
        """Poses (xyz, wxyz in the world) of the task's objects where the rig knows them (a simulation);
        a real rig does not, and returns none."""
        return {}

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
