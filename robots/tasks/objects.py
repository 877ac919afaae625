"""Simple, fast-to-simulate task objects built from primitives (no meshes needed)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robots.errors import ConfigError
from robots.mjcf_scene import WORLD_CONAFFINITY, WORLD_CONTYPE
from robots.rotations import matrix_to_quat


@dataclass(frozen=True)
class CupGeometry:
    """A tapered, stackable cup; its body frame sits at the centre of the outside of its bottom."""

    bottom_radius: float = 0.028  # outer radius at the bottom, m
    top_radius: float = 0.040  # outer radius at the rim, m
    height: float = 0.085  # m
    wall: float = 0.004  # wall and bottom thickness, m
    segments: int = 14  # wall boxes around the circumference
    mass: float = 0.06  # kg

    def __post_init__(self) -> None:
        if not 0 < self.bottom_radius <= self.top_radius:
            raise ConfigError(
                f"cup radii must satisfy 0 < bottom <= top, got {self.bottom_radius}, {self.top_radius}"
            )
        if self.segments < 6:
            raise ConfigError(f"cup segments must be >= 6, got {self.segments}")

    def inner_radius_at(self, z: float) -> float:
        """Inner wall radius at height ``z`` above the bottom."""
        return self.bottom_radius + (self.top_radius - self.bottom_radius) * z / self.height - self.wall

    def outer_radius_at(self, z: float) -> float:
        return self.bottom_radius + (self.top_radius - self.bottom_radius) * z / self.height

    def lowest_z(self, p_world_bottom: np.ndarray, R_world_cup: np.ndarray) -> float:
        """Height of the cup's lowest outer point: a tipped cup lying on its side has its bottom centre a
        radius up, but its lowest point still on the table (how far a cup is *lifted* reads this)."""
        axis = R_world_cup[:, 2]
        spread = float(np.sqrt(max(0.0, 1.0 - axis[2] ** 2)))  # a rim circle's reach below its centre
        bottom = p_world_bottom[2] - self.bottom_radius * spread
        top = p_world_bottom[2] + self.height * axis[2] - self.top_radius * spread
        return float(min(bottom, top))

    def nest_height(self, offset: float = 0.0) -> float:
        """Height of a nested copy's bottom above this cup's bottom where the walls meet, with the two
        axes parallel and ``offset`` m apart: every millimetre off the axis catches the copy
        ``1 / slope`` (about 7) mm higher."""
        if offset < 0:
            raise ConfigError(f"nest offset must be >= 0, got {offset}")
        slope = (self.top_radius - self.bottom_radius) / self.height
        return (self.wall + offset) / slope


def add_cup(
    spec: mujoco.MjSpec, name: str, rgba: list[float], geom: CupGeometry | None = None
) -> CupGeometry:
    """Add a free-floating cup body called ``name`` (bottom disk + tilted wall boxes)."""
    g = geom or CupGeometry()
    body = spec.worldbody.add_body(name=name)
    body.add_freejoint(name=f"{name}_free")
    total_area = 0.0
    parts = []
    dr = g.top_radius - g.bottom_radius
    slant = float(np.hypot(dr, g.height))
    half_w = np.pi * g.top_radius / g.segments * 1.15
    for k in range(g.segments):
        th = 2 * np.pi * k / g.segments
        c, s = np.cos(th), np.sin(th)
        along = np.array([c * dr, s * dr, g.height]) / slant
        normal = np.array([c * g.height, s * g.height, -dr]) / slant
        tangent = np.array([-s, c, 0.0])
        center_r = (g.bottom_radius + g.top_radius) / 2
        pos = np.array([c * center_r, s * center_r, g.height / 2]) - normal * g.wall / 2
        quat = matrix_to_quat(np.stack([normal, tangent, along], axis=1))
        parts.append(("box", [g.wall / 2, half_w, slant / 2], pos, quat))
        total_area += 4 * half_w * slant / 2
    bottom_area = np.pi * g.bottom_radius**2
    parts.append(
        ("cyl", [g.bottom_radius, g.wall / 2, 0], np.array([0, 0, g.wall / 2]), np.array([1, 0, 0, 0.0]))
    )
    density = g.mass / ((total_area + bottom_area) * g.wall)
    for i, (kind, size, pos, quat) in enumerate(parts):
        geom = body.add_geom(
            name=f"{name}_g{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX if kind == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=size, pos=list(pos), quat=list(quat), rgba=rgba, density=density,
            contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY, friction=[1.0, 0.01, 0.001],
        )  # fmt: skip
        geom.condim = 4
    return g
