"""Picking an upright object up with one hand, as the bimanual experts do it, and running per-side plans
side by side.

:func:`pick` turns the hand into its grasp high above the table, comes in behind the object, looks
again, closes, lifts, and checks that the object is held — re-grasping where the object now stands if
not, and, when asked (the ``regrasp`` disturbance), setting it down and grasping it again on purpose.
The timings differ per object and task (:class:`PickTiming`); the logic is the same.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from robots.errors import ConfigError
from robots.sharpa_wave import Side
from robots.tasks.stack_cup_script import closed_hand
from teleop.experts.expert import OPEN_HAND, TaskExpert
from teleop.experts.side_grasp import SideGrasp


@dataclass(frozen=True)
class PickTiming:
    """Durations (s) and distances (m) of one pick."""

    turn: float | None = 1.0  # into the grasp orientation, high above the object (None: already turned)
    hover: float | None = None  # then at the grasp's own yaw, still high (None: go on directly)
    approach: float = 0.8  # down to 8 cm behind, 10 cm up (first attempt)
    approach_again: float = 1.0  # the same on a later attempt
    pre: float = 1.0  # in to 7 cm behind, at grasp height
    final: float = 0.8  # in to the grasp
    final_redo: float = 0.6  # in to the grasp right after a deliberate do-over
    settle: float = 0.0  # pause before closing (0: none)
    close: float = 0.8  # closing the hand
    lift: float = 1.2  # lifting
    lift_height: float = 0.13  # how high
    hold: float = 0.0  # pause after lifting (0: none)
    release: float = 0.6  # opening the hand in a do-over
    miss_open: float = 0.6  # opening after a missed grasp
    miss_back: float = 0.8  # backing off after a missed grasp
    max_grasps: int = 3  # attempts before giving up

    def __post_init__(self) -> None:
        if self.max_grasps < 1:
            raise ConfigError(f"max_grasps must be >= 1, got {self.max_grasps}")
        if not self.lift_height > 0:
            raise ConfigError(f"lift_height must be > 0 m, got {self.lift_height}")


def pick(
    expert: TaskExpert,
    side: Side,
    name: str,
    grasp: SideGrasp,
    held: Callable[[], bool],
    regrasp: bool = False,
    timing: PickTiming | None = None,
) -> Iterator[None]:
    """Grasp body ``name`` with ``side``'s hand and lift it; ``expert.holding[side]`` says if it worked."""
    t = timing or PickTiming()
    S = expert.script[side]
    grip = expert.gloves[side].shape_for_joints(closed_hand())
    # Turn into the grasp out of the yaw-0 side grasp, high above the table: straight from home the arm's
    # IK takes the branch with its wrist below the hand, which then runs into the table.
    p = expert.body_pos(name)
    if t.turn is not None:
        S.add(t.turn, dataclasses.replace(grasp, yaw=0.0).T_base_wrist(p, back=0.08, up=0.12), OPEN_HAND)
    if t.hover is not None:
        S.add(t.hover, grasp.T_base_wrist(p, back=0.08, up=0.12))
    redo = False  # after a do-over the open hand is still at the object: no need to come in again
    for attempt in range(t.max_grasps):
        if not redo:
            p = expert.body_pos(name)
            S.add(t.approach if attempt == 0 else t.approach_again, grasp.T_base_wrist(p, back=0.08, up=0.10),
                  OPEN_HAND)  # fmt: skip
            S.add(t.pre, grasp.T_base_wrist(p, back=0.07))
            yield
        p = expert.body_pos(name)  # look again before the final approach
        S.add(t.final_redo if redo else t.final, grasp.T_base_wrist(p))
        redo = False
        if t.settle:
            S.add(t.settle)
        S.add(t.close, hand=grip)
        S.add(t.lift, grasp.T_base_wrist(p, up=t.lift_height))
        if t.hold:
            S.add(t.hold)
        yield
        if regrasp and attempt == 0:
            # A human-like do-over: set it down, let go, ease back a little and grasp again. Cheap (about
            # 5 s all told), so that an episode with one still fits its time budget.
            expert.notes.append(f"{side}: re-grasp (disturbance)")
            regrasp, redo = False, True
            p = expert.body_pos(name)
            S.add(0.8, grasp.T_base_wrist(p, up=0.005 - p[2]))
            S.add(t.release, hand=OPEN_HAND)
            S.add(0.4, grasp.T_base_wrist(p, back=0.03, up=0.005 - p[2]))
            yield
            continue
        if held():
            expert.holding[side] = True
            return
        expert.notes.append(f"{side}: grasp {attempt + 1} missed, re-grasping")
        S.add(t.miss_open, hand=OPEN_HAND)
        S.add(t.miss_back, grasp.T_base_wrist(expert.body_pos(name), back=0.08, up=0.10))
        yield
    expert.notes.append(f"{side}: gave up, the {name} is not in the hand")


def lift_held(
    expert: TaskExpert,
    side: Side,
    name: str,
    grip: np.ndarray | None = None,
    lift_to: float = 0.13,
    close: float = 0.5,
    lift: float = 1.0,
    hold: float = 0.3,
) -> Iterator[None]:
    """Take over an object ``side``'s hand already holds (a policy's grasp, :attr:`TaskExpert.takeover`):
    close the hand to the expert's own grip (``grip``, a glove shape; default the wrap :func:`pick`
    closes to) and lift until the object's bottom is ``lift_to`` above the table (never lower it), so
    what follows starts from where the expert's own pick would have left it."""
    S = expert.script[side]
    S.add(close, hand=expert.gloves[side].shape_for_joints(closed_hand()) if grip is None else grip)
    T, _ = S.last
    T[2, 3] += max(0.0, lift_to - expert.body_pos(name)[2])
    S.add(lift, T)
    if hold:
        S.add(hold)
    yield


def back_off(
    expert: TaskExpert, side: Side, approach: np.ndarray, back: float = 0.08, up: float = 0.06
) -> Iterator[None]:
    """Open ``side``'s hand where it is and draw the wrist ``back`` m against ``approach`` (the grasp's
    approach direction) and ``up`` m up: how a takeover leaves a grasp a policy had under way, or an
    object the policy set down, before the expert's own plan goes on."""
    S = expert.script[side]
    S.add(0.6, hand=OPEN_HAND)
    T, _ = S.last
    T[:3, 3] -= back * np.asarray(approach, float)
    T[2, 3] += up
    S.add(0.8, T)
    yield


def resume_pick(
    expert: TaskExpert,
    side: Side,
    name: str,
    grasp: SideGrasp,
    held: Callable[[], bool],
    timing: PickTiming | None = None,
    lift_to: float = 0.13,
) -> Iterator[None]:
    """Take over a grasp a policy had under way (the hand at the object, not yet holding it up): close
    and lift as the expert would; if the object is then not held, open, back off and pick it anew.
    Sets ``expert.holding[side]``."""
    yield from lift_held(expert, side, name, lift_to=lift_to)
    if held():
        expert.notes.append(f"{side}: takeover: the grasp under way on the {name} completed")
        expert.holding[side] = True
        return
    yield from back_off(expert, side, grasp.approach)
    yield from pick(expert, side, name, grasp, held, False, timing)


def parallel(*plans: Iterator[None]) -> Iterator[None]:
    """Run per-side plans side by side: each queues on its own side, all play, each looks again."""
    active = list(plans)
    while active:
        for p in list(active):
            try:
                next(p)
            except StopIteration:
                active.remove(p)
        if active:
            yield
