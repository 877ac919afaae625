"""Stack Cup (paper, Appendix C): with the right hand, grasp the red cup, align it above the blue cup
and place it down into it.

Stages: P1 ``grasp_cup`` — the red cup is lifted off the table (its lowest point >= 2 cm up, touching
neither the table nor the blue cup) while the right hand touches it. P2 ``stack_cup`` — the red cup sits
nested in the blue one: axes within ``align_tol`` of each other, its bottom between the blue cup's bottom
and rim, both upright. Success: stacked, and the right hand has let go.
"""

from __future__ import annotations

import mujoco
import numpy as np

from robots.errors import TaskSetupError
from robots.tasks.base import Task, TaskStatus
from robots.tasks.objects import CupGeometry, add_cup
from robots.tasks.registry import register_task

PICK, BASE = "cup_red", "cup_blue"


@register_task("stack_cup")
class StackCup(Task):
    instruction = "Use the right hand to grasp the red cup and stack it into the blue cup."
    stages = ("grasp_cup", "stack_cup")

    # Initial-condition randomization (rig base frame, m): both cups in front of the right arm, the red
    # one nearer the robot and to the right, the blue one farther and to the left.
    red_region = ((0.36, 0.46), (-0.34, -0.18))  # (x range, y range)
    blue_region = ((0.50, 0.58), (-0.22, -0.02))
    min_separation = 0.13
    lift_height = 0.02  # P1: the red cup's lowest point at least this far above the table
    align_tol = 0.015  # P2: horizontal offset between the cup axes
    max_tilt_deg = 20.0  # P2: both cups upright within this angle

    def __init__(self) -> None:
        self.cup = CupGeometry()
        self._ids: dict[str, int] = {}

    def build(self, spec: mujoco.MjSpec) -> None:
        add_cup(spec, PICK, [0.85, 0.18, 0.15, 1.0], self.cup)
        add_cup(spec, BASE, [0.15, 0.35, 0.85, 1.0], self.cup)

    def bind(self, model: mujoco.MjModel) -> None:
        ids = {
            PICK: model.body(PICK).id,
            BASE: model.body(BASE).id,
            "table": model.geom("table").id,
        }
        for key, cup in (("pick", PICK), ("base", BASE)):
            jid = model.joint(f"{cup}_free").id
            ids[f"{key}_qadr"], ids[f"{key}_vadr"] = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
        self._ids = ids
        right_root = model.body("right_hand_flange").id
        self._right_hand_bodies = {b for b in range(model.nbody) if _is_descendant(model, b, right_root)}

    def sample_positions(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(red xy, blue xy) at least ``min_separation`` apart."""
        (rx, ry), (bx, by) = self.red_region, self.blue_region
        for _ in range(1000):
            a = rng.uniform([rx[0], ry[0]], [rx[1], ry[1]])
            b = rng.uniform([bx[0], by[0]], [bx[1], by[1]])
            if np.linalg.norm(a - b) >= self.min_separation:
                return a, b
        raise TaskSetupError("could not place the cups apart; the region is too small")

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        red, blue = self.sample_positions(rng)
        for key, xy in (("pick", red), ("base", blue)):
            yaw = rng.uniform(-np.pi, np.pi)
            adr, vadr = self._ids[f"{key}_qadr"], self._ids[f"{key}_vadr"]
            data.qpos[adr : adr + 3] = [xy[0], xy[1], 0.0005]
            data.qpos[adr + 3 : adr + 7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
            data.qvel[vadr : vadr + 6] = 0.0

    def place(self, data: mujoco.MjData, cup: str, pos: np.ndarray, quat: np.ndarray | None = None) -> None:
        """Put a cup at a pose (for hand-made states in tests and for scripted resets)."""
        adr = self._ids["pick_qadr" if cup == PICK else "base_qadr"]
        data.qpos[adr : adr + 3] = pos
        data.qpos[adr + 3 : adr + 7] = [1, 0, 0, 0] if quat is None else quat

    def _contacts(self, model: mujoco.MjModel, data: mujoco.MjData) -> set[tuple[str, str]]:
        """Pairs among {red, blue, table, hand} that touch."""
        out: set[tuple[str, str]] = set()
        for i in range(data.ncon):
            c = data.contact[i]
            tags = []
            for g in (c.geom1, c.geom2):
                b = model.geom_bodyid[g]
                if b == self._ids[PICK]:
                    tags.append("red")
                elif b == self._ids[BASE]:
                    tags.append("blue")
                elif g == self._ids["table"]:
                    tags.append("table")
                elif b in self._right_hand_bodies:
                    tags.append("hand")
                else:
                    tags.append("other")
            out.add(tuple(sorted(tags)))  # type: ignore[arg-type]
        return out

    def _red_in_blue(self, data: mujoco.MjData) -> np.ndarray:
        """The red cup's bottom centre in the blue cup's frame."""
        red_p, blue_p = data.xpos[self._ids[PICK]], data.xpos[self._ids[BASE]]
        return data.xmat[self._ids[BASE]].reshape(3, 3).T @ (red_p - blue_p)

    def measures(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """``red_height_m``: the red cup's bottom above the table (carrying it over the blue cup's rim
        about ``cup.height``); ``red_lift_m``: its lowest point above the table (P1 needs ``lift_height``;
        a cup knocked over has its bottom a radius up, but is not lifted); ``cup_offset_m``: horizontal
        offset of the red cup from the blue cup's axis (P2 needs ``align_tol``)."""
        rel = self._red_in_blue(data)
        red_p, red_R = data.xpos[self._ids[PICK]], data.xmat[self._ids[PICK]].reshape(3, 3)
        return {
            "red_height_m": float(red_p[2]),
            "red_lift_m": self.cup.lowest_z(red_p, red_R),
            "cup_offset_m": float(np.hypot(rel[0], rel[1])),
        }

    def tilt_deg(self, data: mujoco.MjData) -> dict[str, float]:
        """Each cup's axis from the vertical, degrees, by body name (P2 needs both within
        ``max_tilt_deg``; a cup knocked onto its side is at about 90)."""
        return {
            name: float(np.degrees(np.arccos(np.clip(data.xmat[self._ids[name]][8], -1.0, 1.0))))
            for name in (PICK, BASE)
        }

    def held_on_blue(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        """The right hand touches the red cup while the red cup rests on the blue one, off the table: a
        cup lowered in (or caught on the blue cup's wall) and not yet let go. P1 does not hold then (it
        needs the cup clear of the blue one), so this is how an expert taking over tells the state."""
        touching = self._contacts(model, data)
        return {("hand", "red"), ("blue", "red")} <= touching and ("red", "table") not in touching

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> TaskStatus:
        red_p = data.xpos[self._ids[PICK]]
        red_R = data.xmat[self._ids[PICK]].reshape(3, 3)
        blue_R = data.xmat[self._ids[BASE]].reshape(3, 3)
        contacts = self._contacts(model, data)
        hand_on_red = ("hand", "red") in contacts
        lifted = (  # by its lowest point: a cup knocked over against the hand has its bottom a radius up
            self.cup.lowest_z(red_p, red_R) >= self.lift_height
            and ("red", "table") not in contacts
            and ("blue", "red") not in contacts
        )
        grasp = bool(hand_on_red and lifted)

        cos_tilt = np.cos(np.deg2rad(self.max_tilt_deg))
        upright = red_R[2, 2] >= cos_tilt and blue_R[2, 2] >= cos_tilt
        rel = self._red_in_blue(data)  # red bottom centre along the blue cup's axis
        offset = float(np.hypot(rel[0], rel[1]))
        nested = self.cup.wall * 0.5 <= rel[2] <= self.cup.height
        stacked = bool(upright and offset <= self.align_tol and nested)
        return TaskStatus(
            {"grasp_cup": grasp, "stack_cup": stacked}, success=bool(stacked and not hand_on_red)
        )


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return root == 0
