"""Make Coffee (paper, Appendix C): the left hand picks up the coffee bag and pours it into the cup, the
right hand picks up the kettle and pours water into the cup, and the left hand hands the cup over.

Modelled with primitives: the coffee bag and the kettle are open-topped containers the hands wrap around
(the same shape as the Stack Cup cups), the cup stands between them, and the hand-over target is a zone
in the air above the far side of the table, where a person in front of the workspace would take it.

Pouring is a well-defined motion, not simulated material. The paper's own task pours nothing ("simulated
pouring actions rather than real liquid transfer"), and a handful of spheres would add contacts, slow
the simulation and make the stage depend on how grains bounce off fingers rather than on what the
operator did. A container *pours into the cup* while it is held by its hand, tilted at least
``pour_tilt_deg`` from upright, with its lip — the lowest point of its rim, where a stream would leave
it — above the cup's mouth (horizontally within the cup's inner rim radius, at most ``max_pour_height``
above the rim), and the cup stands upright on the table (bottom below 1 cm). A stage needs that for
``pour_time`` seconds without a break, so the task keeps per-container timers (simulation time, reset
with the episode):
``evaluate`` must see the states of an episode in order, as :class:`~robots.sim_rig.SimRig` gives them.

Stages: P1 ``pour_coffee`` (bag, left hand), P2 ``pour_water`` (kettle, right hand), P3 ``hand_over``:
the cup, upright within ``max_tilt_deg`` and held by the left hand off the table, has its bottom in
``target_zone``. Success: handed over after both pours (each latched since the reset, in order).
"""

from __future__ import annotations

import mujoco
import numpy as np

from robots.errors import ConfigError
from robots.tasks.base import Task, TaskStatus
from robots.tasks.contacts import ContactTags, hand_bodies
from robots.tasks.objects import CupGeometry, add_cup
from robots.tasks.registry import register_task

BAG, KETTLE, CUP = "coffee_bag", "kettle", "coffee_cup"


@register_task("make_coffee")
class MakeCoffee(Task):
    instruction = (
        "Use the left hand to pour the coffee into the cup, then the right hand to pour water from the "
        "kettle, then hand the cup over with the left hand."
    )
    stages = ("pour_coffee", "pour_water", "hand_over")

    # Initial-condition randomization (rig base frame, m): (x range, y range) per object.
    bag_region = ((0.40, 0.46), (0.20, 0.30))  # nearer, a left hand from behind can't reach it
    kettle_region = ((0.38, 0.46), (-0.30, -0.20))
    cup_region = ((0.50, 0.56), (-0.04, 0.04))
    # The hand-over zone: where the cup's bottom centre must be (x, y, z ranges).
    target_zone = ((0.56, 0.72), (0.0, 0.20), (0.08, 0.30))
    pour_tilt_deg = 75.0
    max_pour_height = 0.15
    pour_time = 1.0  # s
    max_tilt_deg = 20.0

    def __init__(self) -> None:
        self.bag = CupGeometry()
        self.kettle = CupGeometry()
        self.cup = CupGeometry()
        self._ids: dict[str, int] = {}
        self._tags: ContactTags | None = None
        self._since: dict[str, float | None] = {BAG: None, KETTLE: None}
        self._poured: dict[str, bool] = {BAG: False, KETTLE: False}

    def build(self, spec: mujoco.MjSpec) -> None:
        add_cup(spec, BAG, [0.45, 0.28, 0.12, 1.0], self.bag)
        add_cup(spec, KETTLE, [0.7, 0.72, 0.76, 1.0], self.kettle)
        add_cup(spec, CUP, [0.95, 0.95, 0.92, 1.0], self.cup)
        (x0, x1), (y0, y1), _ = self.target_zone
        spec.worldbody.add_geom(
            name="handover_mark", type=mujoco.mjtGeom.mjGEOM_BOX, size=[(x1 - x0) / 2, (y1 - y0) / 2, 0.0005],
            pos=[(x0 + x1) / 2, (y0 + y1) / 2, 0.0005], rgba=[0.3, 0.8, 0.4, 0.5], contype=0, conaffinity=0,
        )  # fmt: skip

    def bind(self, model: mujoco.MjModel) -> None:
        ids: dict[str, int] = {}
        for name in (BAG, KETTLE, CUP):
            ids[name] = model.body(name).id
            jid = model.joint(f"{name}_free").id
            ids[f"{name}_qadr"], ids[f"{name}_vadr"] = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
        self._ids = ids
        self._tags = ContactTags(
            model,
            bodies={
                BAG: {ids[BAG]},
                KETTLE: {ids[KETTLE]},
                CUP: {ids[CUP]},
                "left_hand": hand_bodies(model, "left"),
                "right_hand": hand_bodies(model, "right"),
            },
            geoms={"table": {model.geom("table").id}},
        )

    def sample_positions(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """xy of the bag, the kettle and the cup, each uniform in its region."""
        regions = {BAG: self.bag_region, KETTLE: self.kettle_region, CUP: self.cup_region}
        return {k: rng.uniform([x[0], y[0]], [x[1], y[1]]) for k, (x, y) in regions.items()}

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        for name, xy in self.sample_positions(rng).items():
            yaw = rng.uniform(-np.pi, np.pi)
            self.place(data, name, np.array([xy[0], xy[1], 0.0005]), [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
        self.clear_progress()

    def clear_progress(self) -> None:
        """Forget the pour timers and latches (a new episode, or a hand-made state in a test)."""
        self._since = {BAG: None, KETTLE: None}
        self._poured = {BAG: False, KETTLE: False}

    def place(self, data: mujoco.MjData, name: str, pos: np.ndarray, quat=None) -> None:
        """Put an object (``BAG``, ``KETTLE`` or ``CUP``) at a pose, at rest."""
        if name not in (BAG, KETTLE, CUP):
            raise ConfigError(f"unknown object {name!r}; the objects are {BAG!r}, {KETTLE!r}, {CUP!r}")
        adr, vadr = self._ids[f"{name}_qadr"], self._ids[f"{name}_vadr"]
        data.qpos[adr : adr + 3] = pos
        data.qpos[adr + 3 : adr + 7] = [1, 0, 0, 0] if quat is None else quat
        data.qvel[vadr : vadr + 6] = 0.0

    def lip(self, data: mujoco.MjData, name: str) -> np.ndarray:
        """The lowest point of a container's rim (where a pour would leave it), in the rig base frame."""
        geom = self.bag if name == BAG else self.kettle
        p, R = data.xpos[self._ids[name]], data.xmat[self._ids[name]].reshape(3, 3)
        axis = R[:, 2]
        down = np.array([0.0, 0.0, -1.0]) - axis * -axis[2]  # -z projected onto the rim's plane
        n = np.linalg.norm(down)
        rim_centre = p + axis * geom.height
        return rim_centre if n < 1e-9 else rim_centre + geom.top_radius * down / n

    def measures(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """``bag_tilt_deg`` / ``kettle_tilt_deg``: each container's tilt from upright (a pour needs
        ``pour_tilt_deg``); ``bag_lip_offset_m`` / ``kettle_lip_offset_m``: the horizontal distance of its
        lip from the cup's axis (a pour needs it inside the cup's rim); ``cup_zone_m``: how far the cup's
        bottom centre is from the hand-over zone (0 inside it; P3 needs 0)."""
        cup = data.xpos[self._ids[CUP]]
        out: dict[str, float] = {}
        for name, key in ((BAG, "bag"), (KETTLE, "kettle")):
            cos_tilt = float(np.clip(data.xmat[self._ids[name]].reshape(3, 3)[2, 2], -1.0, 1.0))
            out[f"{key}_tilt_deg"] = float(np.degrees(np.arccos(cos_tilt)))
            out[f"{key}_lip_offset_m"] = float(np.hypot(*(self.lip(data, name) - cup)[:2]))
        lo, hi = np.array(self.target_zone).T  # (3,) each
        out["cup_zone_m"] = float(np.linalg.norm(np.maximum(0.0, np.maximum(lo - cup, cup - hi))))
        return out

    def _pouring(self, data: mujoco.MjData, name: str, hand: str, touch, cup_ok: bool) -> bool:
        R = data.xmat[self._ids[name]].reshape(3, 3)
        tilted = R[2, 2] <= np.cos(np.deg2rad(self.pour_tilt_deg))
        lip, cup = self.lip(data, name), data.xpos[self._ids[CUP]]
        rim_z = cup[2] + self.cup.height
        over = np.hypot(*(lip - cup)[:2]) <= self.cup.inner_radius_at(self.cup.height)
        above = rim_z <= lip[2] <= rim_z + self.max_pour_height
        return bool(cup_ok and tilted and over and above and touch(name, hand))

    def touching(self, data: mujoco.MjData) -> set[tuple[str, str]]:
        """The tagged bodies in contact now, as sorted name pairs (what a hand holds, what rests where)."""
        assert self._tags is not None, "bind() the task to its compiled model first"
        return self._tags.pairs(data)

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> TaskStatus:
        contacts = self.touching(data)

        def touch(a: str, b: str) -> bool:
            return (min(a, b), max(a, b)) in contacts

        cup_p, cup_R = data.xpos[self._ids[CUP]], data.xmat[self._ids[CUP]].reshape(3, 3)
        upright = cup_R[2, 2] >= np.cos(np.deg2rad(self.max_tilt_deg))
        on_table = cup_p[2] < 0.01  # standing on the table, not lifted
        pours = {}
        for name, hand in ((BAG, "left_hand"), (KETTLE, "right_hand")):
            now = self._pouring(data, name, hand, touch, bool(upright and on_table))
            since = self._since[name]
            if not now or (since is not None and data.time < since):  # broken off, or time ran backwards
                since = None
            if now and since is None:
                since = float(data.time)
            self._since[name] = since
            pours[name] = since is not None and data.time - since >= self.pour_time - 1e-9
        self._poured[BAG] = self._poured[BAG] or pours[BAG]
        self._poured[KETTLE] = self._poured[KETTLE] or (pours[KETTLE] and self._poured[BAG])
        (x0, x1), (y0, y1), (z0, z1) = self.target_zone
        in_zone = x0 <= cup_p[0] <= x1 and y0 <= cup_p[1] <= y1 and z0 <= cup_p[2] <= z1
        handed = bool(in_zone and upright and touch(CUP, "left_hand") and not touch(CUP, "table"))
        return TaskStatus(
            {"pour_coffee": bool(pours[BAG]), "pour_water": bool(pours[KETTLE]), "hand_over": handed},
            success=bool(handed and self._poured[BAG] and self._poured[KETTLE]),
        )
