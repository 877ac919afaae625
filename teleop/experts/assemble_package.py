"""The Assemble Package expert: both hands pick up their part at once, the right hand holds the black
part up in front of the robot, and the left hand lowers the transparent part into it and lets go.

Both hands grasp from behind (fingers pointing away from the robot), so at the assembly point the right
hand is on the right of the package and the left hand on its left, and the arms never cross. Closed loop:
each hand aims at its part where it stands, re-grasps if the part did not come up with it, and before
lowering the left hand corrects its aim by the measured offset between the two parts' axes.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from robots.sharpa_wave import Side
from robots.tasks.assemble_package import BLACK, CLEAR
from teleop.experts.expert import OPEN_HAND, TaskExpert
from teleop.experts.pick import PickTiming, parallel, pick
from teleop.experts.registry import register_expert
from teleop.experts.side_grasp import SideGrasp, align_z, pose, wrist_for_object

# Where the right hand sets the black part down: its bottom centre, in the rig base frame, m.
ASSEMBLY_POINT = np.array([0.47, -0.08, 0.0])
BLACK_GRASP_HEIGHT = 0.045  # wrist above the black part's bottom, m (its rim stays below the thumb)
CLEAR_GRASP_HEIGHT = 0.125  # wrist above the transparent part's bottom: fingers clear the black rim
HOVER = 0.06  # the transparent part's bottom above its seat before lowering, m


PICK_TIMING = PickTiming(hover=0.8, settle=0.2, hold=0.3)


@register_expert("assemble_package")
class AssemblePackageExpert(TaskExpert):
    task = "assemble_package"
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
        L, R = self.script["left"], self.script["right"]
        grasps = self._grasps()
        seat = self.rig.task.seat_height()  # type: ignore[union-attr]
        self.holding: dict[Side, bool] = {"left": False, "right": False}
        regrasp_side = (
            self.rng.choice(["left", "right"]) if self.rng.random() < self.disturbances.regrasp_prob else None
        )
        yield from parallel(
            self.pick("right", BLACK, "pick_black", grasps["right"], regrasp_side == "right"),
            self.pick("left", CLEAR, "pick_transparent", grasps["left"], regrasp_side == "left"),
        )
        if not all(self.holding.values()):
            return
        # The right hand sets the black part down, upright, at the assembly point and lets go of it; the
        # left hand meanwhile straightens the transparent part in the air and waits above that point.
        T_w_black = np.linalg.inv(self.T_base_wrist("right")) @ self._pose(BLACK)
        T_w_clear = np.linalg.inv(self.T_base_wrist("left")) @ self._pose(CLEAR)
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
