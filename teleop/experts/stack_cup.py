"""The Stack Cup expert: the right hand grasps the red cup from the side, carries it over the blue cup,
lowers it in and lets go.

Closed loop, like an operator watching the scene: it aims at the red cup where it actually stands;
if the cup is not in the hand after lifting it opens, backs off and grasps again where the cup now is;
before lowering it compares the cup's axis to the blue cup's and corrects the wrist by the difference
(with ``Disturbances.aim_m`` its grasps and its carry land off the spot it aimed at, as a person's do).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from robots.tasks.stack_cup import BASE, PICK
from robots.tasks.stack_cup_script import FINGER_REACH, PALM_TO_CUP_AXIS, R_GRASP, closed_hand
from teleop.experts.expert import OPEN_HAND, TaskExpert
from teleop.experts.pick import lift_held
from teleop.experts.registry import register_expert

# The grasp geometry of the joint-space script (palm behind the cup, fingers around it, thumb up), with
# the wrist higher on the cup: the fingers then stay clear of the blue rim when the cups nest.
GRASP_HEIGHT = 0.065  # wrist above the cup bottom, m
# A held cup resting on the blue one within this of its axis is let go where it is: the tapered walls
# centre it (the loose operator's lowerings, up to 8 mm off, all stacked); farther off it is lifted
# clear and placed again.
LET_GO_WITHIN = 0.008  # m
# A cup this far from upright has fallen over (on its side the taper lays it at about 83 deg): nearer,
# it may only be leaning on the other cup or pressed by the hand, and settles back when let go (cued
# takeovers found the blue cup at up to 26 deg under a held red cup, and stacked).
KNOCKED_OVER_DEG = 60.0


def wrap_joints() -> np.ndarray:
    """22 SharpaWave joints of a wrapping grasp around a cup (the joint-space script's closed hand)."""
    return closed_hand(1.0)


@register_expert("stack_cup")
class StackCupExpert(TaskExpert):
    task = "stack_cup"
    supports_takeover = True
    max_grasps = 3  # attempts before giving up on the cup
    max_corrections = 2  # aim corrections above the blue cup

    def _wrist_at(self, p: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R_GRASP, p
        return T

    def _beside(self, p_cup: np.ndarray, dx: float = 0.0, dz: float = 0.0) -> np.ndarray:
        return self._wrist_at(
            np.array(
                [p_cup[0] - PALM_TO_CUP_AXIS + dx, p_cup[1] + FINGER_REACH, p_cup[2] + GRASP_HEIGHT + dz]
            )
        )

    def _cup_in_hand(self) -> bool:
        status = self.rig.task_status()
        return bool(status.stages["grasp_cup"])

    def _cup_on_blue_in_hand(self) -> bool:
        return self.rig.task.held_on_blue(self.rig.model, self.rig.data)  # type: ignore[union-attr]

    def _no_correction(self) -> str:
        """Why no plan of this expert's has anything to do from here ("": one has). The task may be done
        already (reaching for a stacked cup can only knock it over). It grasps an upright cup from the
        side and stacks it on an upright blue cup; it cannot right a knocked-over cup, and re-grasping
        one only pushes it about until the time is up (the episode is lost either way)."""
        if self.rig.task_status().success:
            return "the cup is already stacked, the hand off it: nothing to correct"
        tilt = self.rig.task.tilt_deg(self.rig.data)  # type: ignore[union-attr]
        if tilt[BASE] > KNOCKED_OVER_DEG:
            return f"the blue cup is knocked over ({tilt[BASE]:.0f} deg from upright): giving up"
        if tilt[PICK] > KNOCKED_OVER_DEG and not self._cup_in_hand():
            return f"the red cup is knocked over ({tilt[PICK]:.0f} deg from upright): giving up"
        return ""

    @classmethod
    def takeover_cue(cls, rig) -> str | None:
        """The cup rests on the blue cup with the hand still on it: where LiMA's Stack Cup failures hold
        on (caught on the blue cup's wall, never let go). The expert's own demonstrations spend about
        1.5 s so (lowered in, the hand opened over 1 s): a shorter cue also fires on a policy about to
        let go well, and the expert then lets go as it would have (within ``LET_GO_WITHIN``)."""
        if rig.task.held_on_blue(rig.model, rig.data):
            return "the cup rests on the blue cup in the hand"
        return None

    def plan(self) -> Iterator[None]:
        grip = self.gloves["right"].shape_for_joints(wrap_joints())
        nest = self.rig.task.cup.nest_height()  # type: ignore[union-attr]
        regrasp = self.rng.random() < self.disturbances.regrasp_prob
        if self.takeover and (why := self._no_correction()):
            self.notes.append(f"takeover: {why}")
            return
        if self.takeover and self._cup_on_blue_in_hand():  # a policy lowered it in but kept holding it
            offset = self.rig.task_measures()["cup_offset_m"]
            where = f"{100 * offset:.1f} cm off the axis"
            if offset <= LET_GO_WITHIN:
                self.notes.append(f"takeover: the cup rests on the blue cup {where}: letting go")
                yield from self._let_go(self.script["right"].last[0])
                return
            self.notes.append(f"takeover: the cup rests on the blue cup {where}: lifting it clear")
            yield from lift_held(self, "right", PICK, grip)
        elif self.takeover and self._cup_in_hand():  # a policy's grasp: close the hand on it, lift it clear
            self.notes.append("takeover: the cup is in the hand")
            yield from lift_held(self, "right", PICK, grip)
        else:
            yield from self._grasp(grip, regrasp)
            if not self._cup_in_hand():
                return
        yield from self._carry_and_place(nest)

    def _grasp(self, grip: np.ndarray, regrasp: bool) -> Iterator[None]:
        """Grasp the red cup from the side, up to ``max_grasps`` times (a missed grasp is tried again)."""
        R = self.script["right"]
        for attempt in range(self.max_grasps):
            red = self.body_pos(PICK)
            R.add(1.5 if attempt == 0 else 1.0, self._beside(red, dx=-0.08, dz=0.10), OPEN_HAND)
            R.add(1.0, self._beside(red, dx=-0.07))
            yield
            red = self.body_pos(PICK) + self.aim_error()  # look again before the final approach
            R.add(0.8, self._beside(red))
            R.add(0.2)
            R.add(0.8, hand=grip)
            R.add(1.2, self._beside(red, dz=0.13))
            R.add(0.3)
            yield
            if regrasp and attempt == 0:  # a human-like do-over: set it down, let go, grasp again
                self.notes.append("re-grasp (disturbance)")
                regrasp = False
                R.add(1.0, self._beside(self.body_pos(PICK), dz=0.005 - self.body_pos(PICK)[2]))
                R.add(0.6, hand=OPEN_HAND)
                R.add(0.6, self._beside(self.body_pos(PICK), dx=-0.07))
                yield
                continue
            if self._cup_in_hand():
                break
            self.notes.append(f"grasp {attempt + 1} missed: re-grasping")
            R.add(0.6, hand=OPEN_HAND)
            R.add(0.8, self._beside(self.body_pos(PICK), dx=-0.08, dz=0.10))
            yield
        else:
            self.notes.append("gave up: the cup is not in the hand")

    def loose_offset(self) -> np.ndarray | None:
        """(3,) horizontal offset the cup is lowered with (``Disturbances.loose_lower_prob``), or None."""
        d = self.disturbances
        if not d.loose_lower_prob or self.rng.random() >= d.loose_lower_prob:
            return None
        r = self.rng.uniform(d.loose_lower_m / 3, d.loose_lower_m)
        a = self.rng.uniform(0.0, 2 * np.pi)
        return np.array([r * np.cos(a), r * np.sin(a), 0.0])

    def _carry_and_place(self, nest: float) -> Iterator[None]:
        """Carry the held cup over the blue one, correct the aim, lower it in, let go and back off."""
        R = self.script["right"]
        # carry: keep the cup where it sits in the hand, put its axis over the blue cup's
        T_w, _ = R.last
        offset = self.body_pos(PICK) - self.T_base_wrist("right")[:3, 3]
        blue = self.body_pos(BASE)
        R.add(1.8, self._wrist_at(blue + [0, 0, nest + 0.10] - offset + self.aim_error()))
        R.add(0.3)
        yield
        for _ in range(self.max_corrections):
            err = self.body_pos(BASE)[:2] - self.body_pos(PICK)[:2]
            if np.hypot(*err) < 0.004:
                break
            T_w, _ = R.last
            T_w[:2, 3] += err
            R.add(0.5, T_w)
            R.add(0.2)
            yield
        T_w, _ = R.last
        bottom = nest + 0.01  # the cup's bottom this far above the blue cup's when it lets go
        loose = self.loose_offset()
        if loose is not None:  # lowered off the axis: it catches on the wall higher up, and is let go there
            self.notes.append(f"lowered {100 * np.hypot(*loose[:2]):.1f} cm off the axis (disturbance)")
            T_w[:3, 3] += loose
            R.add(0.4, T_w)
            cup = self.rig.task.cup  # type: ignore[union-attr]
            bottom = max(bottom, cup.nest_height(float(np.hypot(*loose[:2]))))
        drop = self.body_pos(PICK)[2] - (self.body_pos(BASE)[2] + bottom)
        T_w[2, 3] -= drop
        R.add(1.4, T_w)
        R.add(0.2)
        yield from self._let_go(T_w)

    def _let_go(self, T_w: np.ndarray) -> Iterator[None]:
        """Open the right hand with the wrist held at ``T_w``, then back off and up, clear of the cups."""
        R = self.script["right"]
        R.add(1.0, hand=OPEN_HAND)  # opened over 1 s: snapping open knocks the cups
        back = T_w.copy()
        back[0, 3] -= 0.06
        R.add(1.0, back)
        up = back.copy()
        up[0, 3] -= 0.02
        up[2, 3] += 0.11
        R.add(0.8, up)
        R.add(0.5)
        yield
