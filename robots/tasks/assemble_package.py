"""Assemble Package (paper, Appendix C): the right hand picks up the black part, the left hand picks up
the transparent part, and the two hands combine them into one package.

Simplified to primitives the SharpaWave hands grasp reliably: the black part is a short tapered canister
(the package's base), the transparent part a taller tapered sleeve that seats inside it, wall on wall,
like the two halves of a nested blister pack. Both stand upright on the table at the start, the black
one in front of the right arm (y < 0), the transparent one in front of the left arm (y > 0). Combining
happens in the air: the right hand holds the base up while the left hand lowers the sleeve into it.

Stages, from simulator state:

- P1 ``pick_black``: the black part is lifted (its lowest point >= ``lift_height`` above the table, touching
  neither the table nor the transparent part) while the right hand touches it.
- P2 ``pick_transparent``: the same for the transparent part and the left hand.
- P3 ``combine``: the transparent part sits inside the black one, resting on it: both upright within
  ``max_tilt_deg``, their axes within ``align_tol``, its bottom inside the black part at least
  ``min_depth`` below the black rim, and the two parts touch. (The walls meet a little above the nominal
  :meth:`AssemblePackage.seat_height`, because the walls are polygons of boxes; depth plus contact does
  not depend on that detail.)

Success: combined, and the left hand has let go of the transparent part (the package holds together).
"""

from __future__ import annotations

import mujoco
import numpy as np

from robots.errors import ConfigError
from robots.tasks.base import Task, TaskStatus
from robots.tasks.contacts import ContactTags, hand_bodies
from robots.tasks.objects import CupGeometry, add_cup
from robots.tasks.registry import register_task

BLACK, CLEAR = "package_black", "package_clear"

# The two parts share a wall slope (about 0.117), so the sleeve seats along the whole wall at once.
BLACK_GEOMETRY = CupGeometry(bottom_radius=0.030, top_radius=0.0411, height=0.095, mass=0.08)
CLEAR_GEOMETRY = CupGeometry(bottom_radius=0.028, top_radius=0.0455, height=0.150, mass=0.05)


@register_task("assemble_package")
class AssemblePackage(Task):
    instruction = (
        "Pick up the black part with the right hand and the transparent part with the left hand, "
        "then put the transparent part into the black part to assemble the package."
    )
    stages = ("pick_black", "pick_transparent", "combine")

    # Initial-condition randomization (rig base frame, m): (x range, y range) per part.
    black_region = ((0.38, 0.48), (-0.32, -0.18))
    clear_region = ((0.40, 0.48), (0.18, 0.32))
    lift_height = 0.02  # P1/P2: the part's lowest point at least this far above the table
    align_tol = 0.008  # P3: horizontal offset between the axes (the seated clearance is about 2 mm)
    min_depth = 0.04  # P3: the sleeve's bottom at least this far below the black part's rim
    max_tilt_deg = 20.0  # P3: both parts upright within this angle

    def __init__(self) -> None:
        self.black, self.clear = BLACK_GEOMETRY, CLEAR_GEOMETRY
        self._ids: dict[str, int] = {}
        self._tags: ContactTags | None = None

    def build(self, spec: mujoco.MjSpec) -> None:
        add_cup(spec, BLACK, [0.08, 0.08, 0.09, 1.0], self.black)
        add_cup(spec, CLEAR, [0.75, 0.88, 0.95, 0.45], self.clear)

    def bind(self, model: mujoco.MjModel) -> None:
        ids = {BLACK: model.body(BLACK).id, CLEAR: model.body(CLEAR).id}
        for name in (BLACK, CLEAR):
            jid = model.joint(f"{name}_free").id
            ids[f"{name}_qadr"], ids[f"{name}_vadr"] = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
        self._ids = ids
        self._tags = ContactTags(
            model,
            bodies={
                "black": {ids[BLACK]},
                "clear": {ids[CLEAR]},
                "left_hand": hand_bodies(model, "left"),
                "right_hand": hand_bodies(model, "right"),
            },
            geoms={"table": {model.geom("table").id}},
        )

    def seat_height(self) -> float:
        """Nominal height of the seated sleeve's bottom above the black part's bottom (where the walls meet).

        The sleeve is stopped either at its bottom edge or at the black part's rim, whichever binds
        first; the inner wall of the black part is its outer wall moved in by ``wall``.
        """
        b, c = self.black, self.clear
        slope_b = (b.top_radius - b.bottom_radius) / b.height
        slope_c = (c.top_radius - c.bottom_radius) / c.height
        at_bottom_edge = (c.bottom_radius - (b.bottom_radius - b.wall)) / slope_b
        at_rim = b.height - (b.top_radius - b.wall - c.bottom_radius) / slope_c
        return float(max(b.wall, at_bottom_edge, at_rim))

    def sample_positions(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(black xy, transparent xy), each uniform in its region."""
        (bx, by), (cx, cy) = self.black_region, self.clear_region
        black = rng.uniform([bx[0], by[0]], [bx[1], by[1]])
        clear = rng.uniform([cx[0], cy[0]], [cx[1], cy[1]])
        return black, clear

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        for name, xy in zip((BLACK, CLEAR), self.sample_positions(rng), strict=True):
            yaw = rng.uniform(-np.pi, np.pi)
            self.place(data, name, np.array([xy[0], xy[1], 0.0005]), [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])

    def place(self, data: mujoco.MjData, part: str, pos: np.ndarray, quat=None) -> None:
        """Put a part (``BLACK`` or ``CLEAR``) at a pose, at rest (hand-made states, scripted resets)."""
        if part not in (BLACK, CLEAR):
            raise ConfigError(f"unknown part {part!r}; the parts are {BLACK!r} and {CLEAR!r}")
        adr, vadr = self._ids[f"{part}_qadr"], self._ids[f"{part}_vadr"]
        data.qpos[adr : adr + 3] = pos
        data.qpos[adr + 3 : adr + 7] = [1, 0, 0, 0] if quat is None else quat
        data.qvel[vadr : vadr + 6] = 0.0

    def measures(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """``black_lift_m`` / ``clear_lift_m``: each part's lowest point above the table (P1/P2 need it
        ``lift_height`` up, in a hand; a part knocked over lies at about 0, not a radius up);
        ``part_offset_m``: the horizontal offset of the transparent part's axis from the black one's (P3
        needs ``align_tol``); ``part_depth_m``: the transparent part's bottom above the black one's, in the
        black part's frame (P3 needs at most the black part's height less ``min_depth``)."""
        p_black, p_clear = data.xpos[self._ids[BLACK]], data.xpos[self._ids[CLEAR]]
        R_black = data.xmat[self._ids[BLACK]].reshape(3, 3)
        R_clear = data.xmat[self._ids[CLEAR]].reshape(3, 3)
        rel = R_black.T @ (p_clear - p_black)
        return {
            "black_lift_m": self.black.lowest_z(p_black, R_black),
            "clear_lift_m": self.clear.lowest_z(p_clear, R_clear),
            "part_offset_m": float(np.hypot(rel[0], rel[1])),
            "part_depth_m": float(rel[2]),
        }

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> TaskStatus:
        assert self._tags is not None, "bind() the task to its compiled model first"
        contacts = self._tags.pairs(data)

        def touch(a: str, b: str) -> bool:
            return (min(a, b), max(a, b)) in contacts

        p_black, p_clear = data.xpos[self._ids[BLACK]], data.xpos[self._ids[CLEAR]]
        R_black = data.xmat[self._ids[BLACK]].reshape(3, 3)
        R_clear = data.xmat[self._ids[CLEAR]].reshape(3, 3)
        parts_touch = touch("black", "clear")

        def picked(tag: str, hand: str, z: float) -> bool:
            # z: the part's lowest point (a part knocked over against the hand has its bottom a radius up)
            return z >= self.lift_height and touch(tag, hand) and not touch(tag, "table") and not parts_touch

        cos_tilt = np.cos(np.deg2rad(self.max_tilt_deg))
        upright = R_black[2, 2] >= cos_tilt and R_clear[2, 2] >= cos_tilt
        rel = R_black.T @ (p_clear - p_black)  # the sleeve's bottom centre in the black part's frame
        aligned = np.hypot(rel[0], rel[1]) <= self.align_tol
        seated = self.black.wall * 0.5 <= rel[2] <= self.black.height - self.min_depth
        combined = bool(upright and aligned and seated and parts_touch)
        left_holds = touch("clear", "left_hand")
        return TaskStatus(
            {
                "pick_black": picked("black", "right_hand", self.black.lowest_z(p_black, R_black)),
                "pick_transparent": picked("clear", "left_hand", self.clear.lowest_z(p_clear, R_clear)),
                "combine": combined,
            },
            success=bool(combined and not left_holds),
        )
