"""The Make Coffee expert: pour from the bag (left hand), pour from the kettle (right hand), then carry the
cup into the hand-over zone (left hand).

Both containers are grasped like the Stack Cup cup (palm against the side, thumb up) while the other hand
waits; a pour carries the container behind the cup and rolls the forearm so the container tips forward
until its lip, computed from where the container actually sits in the hand, is over the cup's mouth.
The bag goes back on the table before the left hand takes the cup.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from robots.sharpa_wave import Side
from robots.tasks.make_coffee import BAG, CUP, KETTLE
from robots.tasks.stack_cup_script import closed_hand
from teleop.experts.assemble_package import parallel
from teleop.experts.expert import OPEN_HAND, TaskExpert
from teleop.experts.registry import register_expert
from teleop.experts.side_grasp import SideGrasp, align_z, pose, wrist_for_object

POUR_TILT_DEG = 100.0  # past horizontal, as one empties a bag
LIP_ABOVE_RIM = 0.035  # the lip's height above the cup's rim while pouring, m
POUR_HOLD_S = 1.5  # how long a pour is held (the task counts one after 1 s)


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@register_expert("make_coffee")
class MakeCoffeeExpert(TaskExpert):
    task = "make_coffee"
    max_grasps = 3

    def pick(self, side: Side, name: str, grasp: SideGrasp, regrasp: bool) -> Iterator[None]:
        """Grasp ``name`` with ``side``'s hand and lift it 10 cm; sets ``self.holding[side]``."""
        S = self.script[side]
        grip = self.gloves[side].shape_for_joints(closed_hand())
        hand = f"{side}_hand"
        for attempt in range(self.max_grasps):
            p = self.body_pos(name)
            S.add(1.3 if attempt == 0 else 1.0, grasp.T_base_wrist(p, back=0.08, up=0.10), OPEN_HAND)
            S.add(0.8, grasp.T_base_wrist(p, back=0.07))
            yield
            p = self.body_pos(name)
            S.add(0.7, grasp.T_base_wrist(p))
            S.add(0.7, hand=grip)
            S.add(1.0, grasp.T_base_wrist(p, up=0.10))
            yield
            if regrasp and attempt == 0:
                self.notes.append(f"{side}: re-grasp (disturbance)")
                regrasp = False
                p = self.body_pos(name)
                S.add(0.8, grasp.T_base_wrist(p, up=0.005 - p[2]))
                S.add(0.5, hand=OPEN_HAND)
                S.add(0.5, grasp.T_base_wrist(self.body_pos(name), back=0.07))
                yield
                continue
            if self._holds(name, hand):
                self.holding[side] = True
                return
            self.notes.append(f"{side}: grasp {attempt + 1} missed, re-grasping")
            S.add(0.5, hand=OPEN_HAND)
            S.add(0.7, grasp.T_base_wrist(self.body_pos(name), back=0.08, up=0.10))
            yield
        self.notes.append(f"{side}: gave up on the {name}")

    def _holds(self, name: str, hand: str) -> bool:
        task = self.rig.task
        pairs = task._tags.pairs(self.rig.data)  # type: ignore[union-attr]
        return (min(name, hand), max(name, hand)) in pairs and self.body_pos(name)[2] > 0.02

    def pour(self, side: Side, name: str) -> Iterator[None]:
        """Carry the held container behind the cup, tip it forward over the cup, hold, straighten."""
        S = self.script[side]
        geom = self.rig.task.bag if name == BAG else self.rig.task.kettle  # type: ignore[union-attr]
        cup_geom = self.rig.task.cup  # type: ignore[union-attr]
        T_w_obj = np.linalg.inv(self.T_base_wrist(side)) @ pose(self.body_pos(name), self.body_R(name))
        R_up = align_z(self.body_R(name))
        cup = self.body_pos(CUP)
        lip_goal = cup + [0.0, 0.0, cup_geom.height + LIP_ABOVE_RIM]
        th = np.deg2rad(POUR_TILT_DEG)
        R_pour = rot_y(th) @ R_up
        axis, down = R_pour[:, 2], np.array([np.cos(th), 0.0, -np.sin(th)])
        p_pour = lip_goal - geom.height * axis - geom.top_radius * down
        # behind the cup, upright, at the height it will pour from
        p_pre = np.array([p_pour[0] - 0.05, p_pour[1], p_pour[2] + 0.05])
        S.add(1.6, wrist_for_object(pose(p_pre, R_up), T_w_obj))
        S.add(1.2, wrist_for_object(pose(p_pour, R_pour), T_w_obj))
        yield
        # look: correct the lip onto the cup's axis once
        lip = self.rig.task.lip(self.rig.data, name)  # type: ignore[union-attr]
        err = lip_goal - lip
        T, _ = S.last
        T[:3, 3] += err
        S.add(0.4, T)
        S.add(POUR_HOLD_S)
        S.add(1.0, wrist_for_object(pose(p_pre, R_up), T_w_obj))
        yield

    def put_back(self, side: Side, name: str, grasp: SideGrasp, home_xy: np.ndarray) -> Iterator[None]:
        S = self.script[side]
        T_w_obj = np.linalg.inv(self.T_base_wrist(side)) @ pose(self.body_pos(name), self.body_R(name))
        R_up = align_z(self.body_R(name))
        spot = np.array([home_xy[0], home_xy[1], 0.06])
        S.add(1.2, wrist_for_object(pose(spot, R_up), T_w_obj))
        S.add(0.6, wrist_for_object(pose(spot - [0, 0, 0.055], R_up), T_w_obj))
        S.add(0.6, hand=OPEN_HAND)
        T, _ = S.last
        T[:3, 3] -= 0.06 * grasp.approach
        S.add(0.6, T)
        yield

    def plan(self) -> Iterator[None]:
        self.holding: dict[Side, bool] = {"left": False, "right": False}
        grasps = {s: SideGrasp(s) for s in ("left", "right")}
        bag_xy = self.body_pos(BAG)[:2]
        regrasp = self.rng.random() < self.disturbances.regrasp_prob
        regrasp_side = self.rng.choice(["left", "right"]) if regrasp else None
        yield from parallel(
            self.pick("left", BAG, grasps["left"], regrasp_side == "left"),
            self.pick("right", KETTLE, grasps["right"], regrasp_side == "right"),
        )
        if not all(self.holding.values()):
            return
        yield from self.pour("left", BAG)
        yield from parallel(self.put_back("left", BAG, grasps["left"], bag_xy), self.pour("right", KETTLE))
        # the right hand takes the kettle back up out of the way; the left hand takes the cup over
        R = self.script["right"]
        T, _ = R.last
        T[:3, 3] += [-0.08, -0.12, 0.05]
        R.add(1.2, T)
        L = self.script["left"]
        cup_grasp = SideGrasp("left")
        for _ in range(2):
            p = self.body_pos(CUP)
            L.add(1.0, cup_grasp.T_base_wrist(p, back=0.07, up=0.02), OPEN_HAND)
            L.add(0.7, cup_grasp.T_base_wrist(p))
            L.add(0.7, hand=self.gloves["left"].shape_for_joints(closed_hand()))
            L.add(0.8, cup_grasp.T_base_wrist(p, up=0.10))
            yield
            if self._holds(CUP, "left_hand"):
                break
            self.notes.append("left: cup grasp missed, re-grasping")
            L.add(0.5, hand=OPEN_HAND)
        (x0, x1), (y0, y1), (z0, z1) = self.rig.task.target_zone  # type: ignore[union-attr]
        goal = np.array([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
        T_w_cup = np.linalg.inv(self.T_base_wrist("left")) @ pose(self.body_pos(CUP), self.body_R(CUP))
        L.add(1.6, wrist_for_object(pose(goal, align_z(self.body_R(CUP))), T_w_cup))
        L.add(0.6)
        yield
