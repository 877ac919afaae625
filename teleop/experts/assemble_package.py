"""The Assemble Package expert: both hands pick up their part at once, the right hand holds the black
part up in front of the robot, and the left hand lowers the transparent part into it and lets go.

Both hands grasp from behind (fingers pointing away from the robot), so at the assembly point the right
hand is on the right of the package and the left hand on its left, and the arms never cross. Closed loop:
each hand aims at its part where it stands, re-grasps if the part did not come up with it, and before
lowering the left hand corrects its aim by the measured offset between the two parts' axes.

Taking over from a policy (``takeover``), a part already in its hand is kept and lifted clear, a part
not held (never picked, or dropped) is picked where it stands now; the assembly then runs as planned.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np

from robots.sharpa_wave import Side
from robots.tasks.assemble_package import BLACK, CLEAR
from teleop.experts.expert import OPEN_HAND, TaskExpert
from teleop.experts.pick import PickTiming, back_off, lift_held, parallel, pick, resume_pick
from teleop.experts.registry import register_expert
from teleop.experts.side_grasp import SideGrasp, align_z, pose, wrist_for_object

# Where the right hand sets the black part down: its bottom centre, in the rig base frame, m.
ASSEMBLY_POINT = np.array([0.47, -0.08, 0.0])
BLACK_GRASP_HEIGHT = 0.045  # wrist above the black part's bottom, m (its rim stays below the thumb)
CLEAR_GRASP_HEIGHT = 0.125  # wrist above the transparent part's bottom: fingers clear the black rim
HOVER = 0.06  # the transparent part's bottom above its seat before lowering, m
PLACED_TOL = 0.03  # takeover: the black part this near the assembly point counts as set down there, m
TURNED_Z = 0.10  # takeover: a wrist this high (m) needs no turn before a pick (see teleop.experts.pick)
NEAR_M = 0.04  # takeover: a wrist this near its grasp pose on the part is mid-grasp, m


PICK_TIMING = PickTiming(hover=0.8, settle=0.2, hold=0.3)


@register_expert("assemble_package")
class AssemblePackageExpert(TaskExpert):
    task = "assemble_package"
    supports_takeover = True
    max_corrections = 2  # aim corrections above the black part

    def _grasps(self) -> dict[Side, SideGrasp]:
        task = self.rig.task
        black, clear = task.black, task.clear  # type: ignore[union-attr]
        return {
            "right": SideGrasp(
                "right", np.pi / 2, black.outer_radius_at(BLACK_GRASP_HEIGHT), BLACK_GRASP_HEIGHT
            ),
            "left": SideGrasp(
                "left", -np.pi / 2, clear.outer_radius_at(CLEAR_GRASP_HEIGHT), CLEAR_GRASP_HEIGHT
            ),
        }

    def _held(self, stage: str) -> bool:
        return bool(self.rig.task_status().stages[stage])

    def pick(self, side: Side, part: str, stage: str, grasp: SideGrasp, regrasp: bool) -> Iterator[None]:
        """Grasp ``part`` with ``side``'s hand and lift it; sets ``self.holding[side]``."""
        return pick(self, side, part, grasp, lambda: self._held(stage), regrasp, PICK_TIMING)

    def plan(self) -> Iterator[None]:
        grasps = self._grasps()
        self.holding: dict[Side, bool] = {"left": False, "right": False}
        placed = self.takeover and self._black_placed()
        yield from parallel(*self._picks(grasps, placed))
        if not all(self.holding.values()):
            return
        yield from self._set_down_and_wait(grasps, placed)
        yield from self._insert(grasps)

    def _picks(self, grasps: dict[Side, SideGrasp], placed: bool) -> list[Iterator[None]]:
        """Each hand's pick, or, taking over from a policy, what is left of it."""
        regrasp_side = (
            self.rng.choice(["left", "right"]) if self.rng.random() < self.disturbances.regrasp_prob else None
        )
        picks = []
        if placed:  # a policy set the black part down where the expert would: leave it there
            self.notes.append("takeover: the package_black stands at the assembly point")
            self.holding["right"] = True
            picks.append(back_off(self, "right", grasps["right"].approach))
        for side, part, stage in (("right", BLACK, "pick_black"), ("left", CLEAR, "pick_transparent")):
            if side == "right" and placed:
                continue
            if self.takeover and self._held(stage):  # a policy's grasp: keep it, lift the part clear
                self.notes.append(f"takeover: the {part} is in the {side} hand")
                self.holding[side] = True
                # the black part only off the table (the transparent one may wait right above it), the
                # transparent part as high as the expert's own pick lifts it
                lift_to = 0.05 if side == "right" else PICK_TIMING.lift_height
                picks.append(lift_held(self, side, part, lift_to=lift_to))
            elif self.takeover and self._near(side, part, grasps[side]):  # mid-grasp: finish, or pick anew
                picks.append(resume_pick(self, side, part, grasps[side], lambda st=stage: self._held(st),
                                         PICK_TIMING, lift_to=0.05 if side == "right" else 0.13))  # fmt: skip
            elif self.takeover and self.T_base_wrist(side)[2, 3] > TURNED_Z:  # already turned, up high
                timing = dataclasses.replace(PICK_TIMING, turn=None, hover=1.0)
                held = lambda st=stage: self._held(st)  # noqa: E731
                picks.append(pick(self, side, part, grasps[side], held, False, timing))
            else:  # not yet picked, or dropped: picked where it stands now
                picks.append(self.pick(side, part, stage, grasps[side], regrasp_side == side))
        return picks

    def _set_down_and_wait(self, grasps: dict[Side, SideGrasp], placed: bool) -> Iterator[None]:
        """The right hand sets the black part down, upright, at the assembly point and lets go of it; the
        left hand meanwhile straightens the transparent part in the air and waits above that point."""
        L, R = self.script["left"], self.script["right"]
        T_w_clear = np.linalg.inv(self.T_base_wrist("left")) @ self._pose(CLEAR)
        if not placed:
            T_w_black = np.linalg.inv(self.T_base_wrist("right")) @ self._pose(BLACK)
            upright_black = align_z(self.body_R(BLACK))
            carry = wrist_for_object(pose(ASSEMBLY_POINT + [0.0, 0.0, 0.10], upright_black), T_w_black)
            R.add(1.6, carry)
            R.add(1.0, wrist_for_object(pose(ASSEMBLY_POINT + [0.0, 0.0, 0.004], upright_black), T_w_black))
            R.add(0.8, hand=OPEN_HAND)
            T_r, _ = R.last
            T_r[:3, 3] -= 0.06 * grasps["right"].approach
            R.add(0.8, T_r)
            T_r[2, 3] += 0.06
            R.add(0.6, T_r)
        waiting = ASSEMBLY_POINT + [0.0, 0.0, self.rig.task.black.height + 0.12]  # type: ignore[union-attr]
        L.add(1.8, wrist_for_object(pose(waiting, align_z(self.body_R(CLEAR))), T_w_clear))
        yield

    def _insert(self, grasps: dict[Side, SideGrasp]) -> Iterator[None]:
        """The left hand aligns the transparent part over the black one (correcting as it measures),
        sets it on, lets go and backs away."""
        L = self.script["left"]
        seat = self.rig.task.seat_height()  # type: ignore[union-attr]

        def clear_wrist(extra: float) -> np.ndarray:
            """Left wrist that puts the transparent part on the black one's axis, ``extra`` above its seat."""
            axis = self.body_R(BLACK)[:, 2]
            T_obj = pose(self.body_pos(BLACK) + axis * (seat + extra), align_z(self.body_R(CLEAR), axis))
            T_w_obj = np.linalg.inv(self.T_base_wrist("left")) @ self._pose(CLEAR)  # re-measured: it may slip
            return wrist_for_object(T_obj, T_w_obj)

        for _ in range(self.max_corrections + 1):
            axis = self.body_R(BLACK)[:, 2]
            err = self.body_pos(BLACK) + axis * (seat + HOVER) - self.body_pos(CLEAR)
            tilt = np.arccos(np.clip(axis @ self.body_R(CLEAR)[:, 2], -1.0, 1.0))
            if np.hypot(*err[:2]) < 0.003 and abs(err[2]) < 0.01 and tilt < np.deg2rad(3):
                break
            L.add(0.6, clear_wrist(HOVER))
            self.hold(0.2)
            yield
        T_l = clear_wrist(0.02)  # a little above the nominal seat: the polygon walls meet higher
        L.add(1.4, T_l)
        L.add(0.2)
        L.add(1.0, hand=OPEN_HAND)  # opened slowly: snapping open knocks the sleeve
        back = T_l.copy()
        back[:3, 3] -= 0.05 * grasps["left"].approach
        L.add(0.8, back)
        back[2, 3] += 0.08
        L.add(0.8, back)
        self.hold(0.5)
        yield

    def _pose(self, body: str) -> np.ndarray:
        return pose(self.body_pos(body), self.body_R(body))

    def _black_placed(self) -> bool:
        """The black part stands upright on the table at the assembly point, not in the right hand."""
        p, R = self.body_pos(BLACK), self.body_R(BLACK)
        near = np.hypot(*(p - ASSEMBLY_POINT)[:2]) < PLACED_TOL
        upright = R[2, 2] > np.cos(np.deg2rad(self.rig.task.max_tilt_deg))  # type: ignore[union-attr]
        return bool(near and p[2] < 0.015 and upright and not self._held("pick_black"))

    def _near(self, side: Side, part: str, grasp: SideGrasp) -> bool:
        """The wrist is at the part's grasp (a grasp under way, not yet lifted)."""
        at = grasp.T_base_wrist(self.body_pos(part))[:3, 3]
        return bool(np.linalg.norm(self.T_base_wrist(side)[:3, 3] - at) < NEAR_M)
