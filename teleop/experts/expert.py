"""Scripted operators for the simulated tasks: closed-loop experts that act through the teleop path.

A :class:`TaskExpert` plans like a person at the rig: it looks at the scene (the simulator's object
poses, the robot's wrist), decides the next few wrist waypoints and hand shapes, watches them being
carried out, and reacts (re-grasps a cup that slipped, corrects its aim before lowering). Its plan is a
generator: queue waypoints on ``self.script[side]``, ``yield`` to let them play, look again.

:class:`ExpertOperator` makes it an operator source: the plans are sampled at tracker and glove rates,
turned into tracker poses and glove angles (:mod:`teleop.experts.operator_script`) and published into
the same :class:`~teleop.operator_state.OperatorState` live devices write, so everything downstream —
guards, filters, clutch, IK, hand map, limits — is what a human's motion would go through.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator

import numpy as np

from retarget.operator_frame import SIDES
from retarget.profile import CalibrationProfile
from robots.errors import ConfigError
from robots.layout import HAND_SLICES
from robots.mjcf_scene import wrist_site
from robots.sharpa_wave import Side
from robots.sim_rig import SimRig
from teleop.experts.operator_script import (
    ClutchMap,
    Disturbances,
    GloveMap,
    SideScript,
    tremor,
)
from teleop.operator_state import OperatorState
from teleop.sources import ScriptedOperator
from teleop.synthetic_operator import WRIST_HOME

OPEN_HAND = np.zeros(20)  # normalized glove shape of a flat, relaxed hand


class TaskExpert(abc.ABC):
    """A scripted operator for one simulated task (see the module docstring)."""

    task: str = ""  # the registered task name this expert solves
    supports_takeover: bool = False  # its plan can start mid-task, from whatever a policy left behind

    def __init__(
        self,
        rig: SimRig,
        profile: CalibrationProfile | None = None,
        disturbances: Disturbances | None = None,
        seed: int = 0,
        takeover: bool = False,
    ):
        """``takeover``: the expert takes the robot over mid-task (a correction after a policy): its
        operator's hands start in the robot hands' current shape, not flat, and its plan skips what is
        already done (a cup already in the hand)."""
        if rig.task is None or rig.task.name != self.task:
            have = None if rig.task is None else rig.task.name
            raise ConfigError(f"{type(self).__name__} solves {self.task!r}, but the rig runs task {have!r}")
        if takeover and not self.supports_takeover:
            raise ConfigError(f"{type(self).__name__} cannot take over mid-task (task {self.task!r})")
        self.takeover = takeover
        self.rig = rig
        self.profile = profile or CalibrationProfile.default("scripted")
        self.disturbances = disturbances or Disturbances()
        self.rng = np.random.default_rng(seed)
        self.gloves = {s: GloveMap(self.profile, s) for s in SIDES}
        self.script: dict[Side, SideScript] = {}
        self.clutch: ClutchMap | None = None
        self.finished = False  # the plan has run to its end
        self.notes: list[str] = []  # what the expert decided along the way (re-grasps, corrections)
        self._plan: Iterator[None] | None = None

    # --- what subclasses write --------------------------------------------------------------
    @abc.abstractmethod
    def plan(self) -> Iterator[None]:
        """Queue waypoints, ``yield`` to let them play, look at the scene, repeat."""

    @classmethod
    def takeover_cue(cls, rig: SimRig) -> str | None:
        """What calls for this expert now, in a state a policy is known to stay stuck in (None: nothing).
        A correction run can take over on it (``TakeoverConfig.cue_seconds``) instead of at a drawn
        time, so that the corrections start where the policy goes wrong. None for an expert without one."""
        return None

    # --- looking at the scene ---------------------------------------------------------------
    def body_pos(self, name: str) -> np.ndarray:
        return self.rig.data.xpos[self.rig.model.body(name).id].copy()

    def body_R(self, name: str) -> np.ndarray:
        return self.rig.data.xmat[self.rig.model.body(name).id].reshape(3, 3).copy()

    def T_base_wrist(self, side: Side) -> np.ndarray:
        """The robot's wrist (hand flange) pose now, in the rig base frame."""
        sid = self.rig.model.site(wrist_site(side)).id
        T = np.eye(4)
        T[:3, :3] = self.rig.data.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = self.rig.data.site_xpos[sid]
        return T

    # --- driving the plan -------------------------------------------------------------------
    def start(self) -> None:
        """Anchor on the robot as it is now (the retargeter anchors on the same pose at engagement)."""
        T0 = {s: self.T_base_wrist(s) for s in SIDES}
        R_track = self.profile.R_rig_tracking.T
        trackers = {}
        for s in SIDES:
            T = np.eye(4)
            T[:3, :3] = R_track @ T0[s][:3, :3]  # the operator's hand looks like the robot's at the start
            T[:3, 3] = WRIST_HOME[s]
            trackers[s] = T
        self.clutch = ClutchMap(self.profile, T0, trackers)
        pace = self.disturbances.pace
        scale = 1.0 + self.rng.uniform(-pace, pace) if pace else 1.0  # no draw: steady seeds stay the same
        target = self.rig.target
        hands = {  # a takeover starts from the hands as they are: a grasp the policy made stays closed
            s: self.gloves[s].shape_for_joints(target[HAND_SLICES[s]]) if self.takeover else OPEN_HAND
            for s in SIDES
        }
        self.script = {s: SideScript(T0[s], hands[s], time_scale=scale) for s in SIDES}
        self._plan = self.plan()
        self.finished = False

    def advance(self, t: float) -> None:
        """Let the plan run up to time ``t``: when every side has played its waypoints, resume it."""
        if self._plan is None:
            self.start()
        while not self.finished and all(sc.end_time <= t for sc in self.script.values()):
            ends = [sc.end_time for sc in self.script.values()]
            for sc in self.script.values():
                sc.restart_at(t)
            try:
                next(self._plan)  # type: ignore[arg-type]
            except StopIteration:
                self.finished = True
                break
            if [sc.end_time for sc in self.script.values()] == ends:  # it only looked: wait a tick
                for sc in self.script.values():
                    sc.add(1.0 / self.rig.fps)

    def wrist(self, side: Side, t: float) -> np.ndarray:
        """(7,) tracker pose at time ``t`` s."""
        self.advance(t)
        T, _ = self.script[side].sample(t - self.disturbances.delay_s)
        d = self.disturbances
        if d.tremor_m:
            T = T.copy()
            T[:3, 3] += tremor(t, side, d.tremor_m, d.tremor_hz)
        assert self.clutch is not None
        return self.clutch.tracker_pose(side, T)

    def glove(self, side: Side, t: float) -> np.ndarray:
        """(20,) glove angles in degrees at time ``t`` s."""
        self.advance(t)
        _, shape = self.script[side].sample(t - self.disturbances.delay_s)
        deg = self.gloves[side].degrees(shape)
        if self.disturbances.glove_noise_deg:
            deg = deg + self.rng.normal(0.0, self.disturbances.glove_noise_deg, deg.shape)
        return deg

    # --- small planning helpers -------------------------------------------------------------
    def aim_error(self) -> np.ndarray:
        """(3,) where the operator's hand ends up off the spot it aimed at, m (``Disturbances.aim_m``),
        horizontal only: a hand lower on a cup runs its fingers into the rim it is lowered into. Zero,
        without a random draw, for a steady operator."""
        aim = self.disturbances.aim_m
        if not aim:
            return np.zeros(3)
        return np.array([*self.rng.normal(0.0, aim, 2), 0.0])

    def hold(self, seconds: float, *sides: Side) -> None:
        for s in sides or SIDES:
            self.script[s].add(seconds)


class ExpertOperator(ScriptedOperator):
    """A :class:`TaskExpert` as an operator source (virtual clock or real time, like any scripted one)."""

    def __init__(
        self,
        expert: TaskExpert,
        state: OperatorState | None = None,
        tracker_hz: float = 120.0,
        glove_hz: float = 90.0,
        duration_s: float | None = None,
    ):
        super().__init__(expert.wrist, expert.glove, state, tracker_hz, glove_hz, duration_s)
        self.expert = expert

    def _publish_until(self, t_rel_ns: int, t0_ns: int) -> int:
        wait = super()._publish_until(t_rel_ns, t0_ns)
        if self.expert.finished:
            self.done.set()  # the session ends the episode here
        return wait
