"""Which tagged things touch: contact pairs read from the simulator, for tasks' progress tests.

A task tags the bodies it cares about (its objects, each robot hand, the table) and asks which tag pairs
are in contact now; everything else counts as ``"other"``. Hands are tagged by walking the body tree
from their flange, so every finger link counts as the hand.
"""

from __future__ import annotations

import mujoco

from robots.sharpa_wave import Side, root_link


def hand_bodies(model: mujoco.MjModel, side: Side) -> set[int]:
    """Ids of the hand flange of ``side`` and of every body below it."""
    root = model.body(root_link(side)).id
    out = set()
    for b in range(model.nbody):
        a = b
        while a > 0 and a != root:
            a = model.body_parentid[a]
        if a == root:
            out.add(b)
    return out


class ContactTags:
    """Maps geoms to tags once; :meth:`pairs` lists the tag pairs that touch in a state."""

    def __init__(self, model: mujoco.MjModel, bodies: dict[str, set[int]], geoms: dict[str, set[int]]):
        self._geom_tag = ["other"] * model.ngeom
        for tag, ids in bodies.items():
            for g in range(model.ngeom):
                if model.geom_bodyid[g] in ids:
                    self._geom_tag[g] = tag
        for tag, ids in geoms.items():
            for g in ids:
                self._geom_tag[g] = tag

    def pairs(self, data: mujoco.MjData) -> set[tuple[str, str]]:
        """Sorted tag pairs of every active contact."""
        out: set[tuple[str, str]] = set()
        for i in range(data.ncon):
            c = data.contact[i]
            a, b = self._geom_tag[c.geom1], self._geom_tag[c.geom2]
            out.add((a, b) if a <= b else (b, a))
        return out
