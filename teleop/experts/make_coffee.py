"""The Make Coffee expert: pour from the bag (left hand), pour from the kettle (right hand), then carry the
cup into the hand-over zone (left hand).

Every grasp comes from behind, like the Assemble Package expert's (fingers pointing away from the robot,
each hand on its own side of what it holds), so the arms never reach across each other: the bag pours
into the cup from its left, the kettle from its right, and the left hand takes the cup from behind-left
while the kettle is still in the air on the right. A pour rolls the forearm so the container tips
sideways, towards the cup, until its lip — computed from where the container actually sits in the hand —
is over the cup's mouth. While one container pours the other waits beside the cup, and the bag goes back
on the table while the kettle pours, so the plan fits the 25 s episode with a re-grasp to spare.

Taking over from a policy (``takeover``): pours already made are not made again, a container or the cup
already in its hand is kept and lifted clear, anything else is picked where it stands now.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from robots.sharpa_wave import Side
from robots.tasks.make_coffee import BAG, CUP, KETTLE
from robots.tasks.stack_cup_script import closed_hand
from teleop.experts.expert import OPEN_HAND, TaskExpert
from teleop.experts.pick import PickTiming, lift_held, parallel, pick
from teleop.experts.registry import register_expert
from teleop.experts.side_grasp import SideGrasp, align_z, pose, wrist_for_object

POUR_TILT_DEG = 100.0  # past horizontal, as one empties a bag
LIP_ABOVE_RIM = 0.035  # the lip's height above the cup's rim while pouring, m
POUR_HOLD_S = 1.2  # how long a pour is held after its correction (the task counts one after 1 s)
# Which way each hand's container tips (towards the cup): the bag is left of it, the kettle right.
TIP_DIRECTION: dict[Side, np.ndarray] = {
    "left": np.array([0.0, -1.0, 0.0]),
    "right": np.array([0.0, 1.0, 0.0]),
}


def tip_rotation(direction: np.ndarray, angle: float) -> np.ndarray:
    """The rotation that tips an upright object's top by ``angle`` towards horizontal ``direction``."""
    k = np.cross([0.0, 0.0, 1.0], direction)
    k /= np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


PICK_TIMING = PickTiming(pre=0.8, final=0.7, final_redo=0.5, close=0.7, lift=1.0, lift_height=0.10,
                         release=0.5, miss_open=0.5, miss_back=0.7)  # fmt: skip


@register_expert("make_coffee")
class MakeCoffeeExpert(TaskExpert):
    task = "make_coffee"
    supports_takeover = True

    def pick(self, side: Side, name: str, grasp: SideGrasp, regrasp: bool) -> Iterator[None]:
        """Grasp ``name`` with ``side``'s hand and lift it 10 cm; sets ``self.holding[side]``."""
        return pick(self, side, name, grasp, lambda: self._holds(name, f"{side}_hand"), regrasp, PICK_TIMING)

    def _holds(self, name: str, hand: str) -> bool:
        task = self.rig.task
        pairs = task.touching(self.rig.data)  # type: ignore[union-attr]
        return (min(name, hand), max(name, hand)) in pairs and self.body_pos(name)[2] > 0.02

    def _pour_poses(self, side: Side, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(wrist beside the cup with the container upright, wrist pouring, lip goal, held T_wrist_obj)."""
        geom = self.rig.task.bag if name == BAG else self.rig.task.kettle  # type: ignore[union-attr]
        cup_geom = self.rig.task.cup  # type: ignore[union-attr]
        T_w_obj = np.linalg.inv(self.T_base_wrist(side)) @ pose(self.body_pos(name), self.body_R(name))
        R_up = align_z(self.body_R(name))
        lip_goal = self.body_pos(CUP) + [0.0, 0.0, cup_geom.height + LIP_ABOVE_RIM]
        u, th = TIP_DIRECTION[side], np.deg2rad(POUR_TILT_DEG)
        R_pour = tip_rotation(u, th) @ R_up
        axis, down = R_pour[:, 2], np.cos(th) * u - np.sin(th) * np.array([0.0, 0.0, 1.0])
        p_pour = lip_goal - geom.height * axis - geom.top_radius * down
        p_pre = p_pour - 0.05 * u + [0.0, 0.0, 0.05]  # beside the cup, upright, a little higher
        pre = wrist_for_object(pose(p_pre, R_up), T_w_obj)
        return pre, wrist_for_object(pose(p_pour, R_pour), T_w_obj), lip_goal, T_w_obj

    def pour(self, side: Side, name: str, pre: np.ndarray, tip: np.ndarray, lip_goal: np.ndarray):
        """From ``pre`` (beside the cup), tip the container over the cup, correct, hold, straighten."""
        S = self.script[side]
        S.add(1.0, tip)
        yield
        lip = self.rig.task.lip(self.rig.data, name)  # type: ignore[union-attr]
        T, _ = S.last
        T[:3, 3] += lip_goal - lip  # look: put the lip onto the cup's axis once
        S.add(0.3, T)
        S.add(POUR_HOLD_S)
        S.add(0.8, pre)
        yield

    def put_back(self, side: Side, name: str, grasp: SideGrasp, home_xy: np.ndarray) -> Iterator[None]:
        S = self.script[side]
        T_w_obj = np.linalg.inv(self.T_base_wrist(side)) @ pose(self.body_pos(name), self.body_R(name))
        R_up = align_z(self.body_R(name))
        spot = np.array([home_xy[0], home_xy[1], 0.06])
        S.add(1.2, wrist_for_object(pose(spot, R_up), T_w_obj))
        S.add(0.6, wrist_for_object(pose(spot - [0, 0, 0.055], R_up), T_w_obj))
        S.add(0.5, hand=OPEN_HAND)
        T, _ = S.last
        T[:3, 3] -= 0.06 * grasp.approach
        S.add(0.5, T)
        T[2, 3] += 0.08  # up before moving on: the open fingers still reach past the bag
        S.add(0.4, T)
        yield

    def _bag_home(self) -> np.ndarray:
        """Where the bag goes back down: where it stands, or (held already, in a takeover) the middle of
        its start region, clear of the cup."""
        if not self._holds(BAG, "left_hand"):
            return self.body_pos(BAG)[:2]
        (x0, x1), (y0, y1) = self.rig.task.bag_region  # type: ignore[union-attr]
        return np.array([(x0 + x1) / 2, (y0 + y1) / 2])

    def plan(self) -> Iterator[None]:
        self.holding: dict[Side, bool] = {"left": False, "right": False}
        grasps = {"left": SideGrasp("left", -np.pi / 2), "right": SideGrasp("right", np.pi / 2)}
        bag_xy = self._bag_home()
        regrasp = self.rng.random() < self.disturbances.regrasp_prob
        regrasp_side = self.rng.choice(["left", "right"]) if regrasp else None
        # Taking over from a policy: pours it already made (latched) are not made again, containers
        # already in their hands are kept and lifted clear, the rest is picked where it stands now.
        reached = self.rig.tracker.reached if self.takeover else {}
        coffee_done, water_done = bool(reached.get("pour_coffee")), bool(reached.get("pour_water"))
        if coffee_done:
            self.notes.append("takeover: the coffee is poured")
        if water_done:
            self.notes.append("takeover: the water is poured")
        needs = {"left": None if coffee_done else BAG, "right": None if water_done else KETTLE}
        yield from parallel(*self._picks(needs, grasps, regrasp_side, coffee_done, bag_xy))
        if not all(self.holding[s] for s, name in needs.items() if name is not None):
            return
        yield from self._pours(grasps, coffee_done, water_done, bag_xy)
        yield from self._take_cup(grasps["left"])

    def _picks(self, needs, grasps, regrasp_side, coffee_done: bool, bag_xy) -> list[Iterator[None]]:
        """Each container the task still needs picked (or, held after a takeover, lifted clear)."""
        picks = []
        for side, name in needs.items():
            if name is None:
                continue
            if self.takeover and self._holds(name, f"{side}_hand"):
                self.notes.append(f"takeover: the {name} is in the {side} hand")
                self.holding[side] = True
                picks.append(lift_held(self, side, name, lift_to=PICK_TIMING.lift_height))
            else:
                picks.append(self.pick(side, name, grasps[side], regrasp_side == side))
        if coffee_done and self._holds(BAG, "left_hand"):  # poured, still held: put it down first
            picks.append(self.put_back("left", BAG, grasps["left"], bag_xy))
        return picks

    def _pours(self, grasps, coffee_done: bool, water_done: bool, bag_xy) -> Iterator[None]:
        """The bag pours while the kettle waits beside the cup; then the kettle pours while the bag goes
        back and the left hand comes to behind the cup."""
        L, R = self.script["left"], self.script["right"]
        if not water_done:
            kettle_pre, kettle_tip, kettle_lip, _ = self._pour_poses("right", KETTLE)
        if not coffee_done:
            # both containers beside the cup, upright; the bag pours while the kettle waits
            bag_pre, bag_tip, bag_lip, _ = self._pour_poses("left", BAG)
            L.add(1.2, bag_pre)
            if not water_done:
                R.add(1.2, kettle_pre)
            yield
            yield from self.pour("left", BAG, bag_pre, bag_tip, bag_lip)
        elif not water_done:
            R.add(1.2, kettle_pre)
            yield
        behind = grasps["left"].T_base_wrist(self.body_pos(CUP), back=0.10, up=0.10)
        behind[1, 3] += 0.04  # well clear of the kettle's hand
        after = []
        if not coffee_done:
            after.append(self.put_back("left", BAG, grasps["left"], bag_xy))
        if not water_done:
            after.append(self.pour("right", KETTLE, kettle_pre, kettle_tip, kettle_lip))
        yield from parallel(*after)
        if not self._holds(CUP, "left_hand"):
            L.add(0.8, behind)
        yield

    def _take_cup(self, cup_grasp: SideGrasp) -> Iterator[None]:
        """The left hand takes the cup (re-grasping once if it missed) to the target zone; the right
        hand takes the kettle out of the way."""
        L, R = self.script["left"], self.script["right"]
        T, _ = R.last
        T[:3, 3] += [0.0, -0.06, 0.0]
        R.add(1.0, T)
        grip = self.gloves["left"].shape_for_joints(closed_hand())
        if self.takeover and self._holds(CUP, "left_hand"):
            self.notes.append("takeover: the cup is in the left hand")
            yield from lift_held(self, "left", CUP, lift_to=0.10, lift=0.8, hold=0.0)
        else:
            for _ in range(2):
                p = self.body_pos(CUP)
                L.add(0.7, cup_grasp.T_base_wrist(p, back=0.07), OPEN_HAND)
                L.add(0.6, cup_grasp.T_base_wrist(p))
                L.add(0.6, hand=grip)
                L.add(0.8, cup_grasp.T_base_wrist(p, up=0.10))
                yield
                if self._holds(CUP, "left_hand"):
                    break
                self.notes.append("left: cup grasp missed, re-grasping")
                L.add(0.5, hand=OPEN_HAND)
        (x0, x1), (y0, y1), (z0, z1) = self.rig.task.target_zone  # type: ignore[union-attr]
        goal = np.array([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
        T_w_cup = np.linalg.inv(self.T_base_wrist("left")) @ pose(self.body_pos(CUP), self.body_R(CUP))
        L.add(1.3, wrist_for_object(pose(goal, align_z(self.body_R(CUP))), T_w_cup))
        L.add(0.5)
        yield
