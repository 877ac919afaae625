"""A robot's kinematic tree: links with inertials and simple shapes, joints with origins and limits.

One neutral representation that the URDF reader fills, the generated SharpaWave hand fills, and the
MuJoCo scene builder and the URDF writer consume. Joint origins follow URDF: the child frame sits at
``xyz`` with fixed-axis ``rpy`` in the parent link frame, and revolute joints turn about ``axis``
expressed in the child frame.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from robots.errors import DescriptionError
from robots.rotations import axis_angle_to_matrix, make_transform, rpy_to_matrix


@dataclass(frozen=True)
class Inertial:
    mass: float  # kg
    com: tuple[float, float, float]  # centre of mass in the link frame, m
    inertia: tuple[float, float, float, float, float, float]  # ixx, iyy, izz, ixy, ixz, iyz about the com


@dataclass(frozen=True)
class Shape:
    """A collision or visual shape in its link frame.

    ``kind`` is ``box`` (size = half extents), ``capsule`` (from ``p0`` to ``p1``, size[0] = radius),
    ``sphere`` (size[0] = radius), ``cylinder`` (size = radius, half length, along z) or ``mesh``
    (``mesh_file`` an absolute path, ``scale`` applied).
    """

    kind: str
    size: tuple[float, ...] = ()
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    p0: tuple[float, float, float] | None = None
    p1: tuple[float, float, float] | None = None
    mesh_file: str | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        if self.kind not in ("box", "capsule", "sphere", "cylinder", "mesh"):
            raise DescriptionError(f"unknown shape kind {self.kind!r}")
        if self.kind == "capsule" and (self.p0 is None or self.p1 is None or len(self.size) < 1):
            raise DescriptionError("a capsule needs p0, p1 and a radius")
        if self.kind == "mesh" and not self.mesh_file:
            raise DescriptionError("a mesh shape needs mesh_file")


@dataclass(frozen=True)
class Link:
    name: str
    inertial: Inertial | None = None
    collisions: tuple[Shape, ...] = ()
    visuals: tuple[Shape, ...] = ()


@dataclass(frozen=True)
class Joint:
    name: str
    type: str  # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    lower: float = 0.0  # rad (or m)
    upper: float = 0.0
    effort: float = 0.0  # N m (or N)
    velocity: float = 0.0  # rad/s (or m/s)

    @property
    def T_parent_child(self) -> np.ndarray:
        """The child frame in the parent link frame at zero joint position."""
        return make_transform(rpy_to_matrix(self.rpy), np.asarray(self.xyz, dtype=float))

    @property
    def actuated(self) -> bool:
        return self.type in ("revolute", "continuous", "prismatic")


@dataclass
class KinematicTree:
    """Links and joints forming a tree with one root link."""

    name: str
    links: dict[str, Link] = field(default_factory=dict)
    joints: list[Joint] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        names = [j.name for j in self.joints]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise DescriptionError(f"{self.name}: joint names must be unique, repeated: {dup}")
        children = [j.child for j in self.joints]
        if len(set(children)) != len(children):
            raise DescriptionError(f"{self.name}: a link has two parent joints")
        for j in self.joints:
            for end in (j.parent, j.child):
                if end not in self.links:
                    raise DescriptionError(f"{self.name}: joint {j.name!r} names unknown link {end!r}")
        roots = [n for n in self.links if n not in set(children)]
        if len(roots) != 1:
            raise DescriptionError(f"{self.name}: expected one root link, found {roots}")

    @property
    def root(self) -> str:
        children = {j.child for j in self.joints}
        return next(n for n in self.links if n not in children)

    def child_joints(self, link: str) -> list[Joint]:
        return [j for j in self.joints if j.parent == link]

    def parent_joint(self, link: str) -> Joint | None:
        return next((j for j in self.joints if j.child == link), None)

    @property
    def actuated_joint_names(self) -> list[str]:
        """Actuated joints in depth-first order from the root."""
        return [j.name for j in self.depth_first_joints() if j.actuated]

    def depth_first_joints(self) -> list[Joint]:
        """Joints ordered so that each joint's whole subtree follows it."""
        order: list[Joint] = []

        def visit(link: str) -> None:
            for j in self.child_joints(link):
                order.append(j)
                visit(j.child)

        visit(self.root)
        return order

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise DescriptionError(f"{self.name}: no joint named {name!r}")

    def renamed(
        self, link_map: dict[str, str], joint_map: dict[str, str], name: str | None = None
    ) -> KinematicTree:
        """A copy with links and joints renamed (names not in the maps stay)."""
        links = {
            link_map.get(k, k): dataclasses.replace(v, name=link_map.get(k, k)) for k, v in self.links.items()
        }
        joints = [
            dataclasses.replace(
                j,
                name=joint_map.get(j.name, j.name),
                parent=link_map.get(j.parent, j.parent),
                child=link_map.get(j.child, j.child),
            )
            for j in self.joints
        ]
        return KinematicTree(name or self.name, links, joints)

    def without_shapes(self) -> KinematicTree:
        """The same kinematics and inertials with no collision or visual shapes (for IK models)."""
        links = {k: dataclasses.replace(v, collisions=(), visuals=()) for k, v in self.links.items()}
        return KinematicTree(self.name, links, list(self.joints))

    def graft(self, other: KinematicTree, parent_link: str, joint: Joint) -> KinematicTree:
        """This tree with ``other`` attached under ``parent_link`` through the fixed ``joint``."""
        clash = set(self.links) & set(other.links)
        if clash:
            raise DescriptionError(
                f"cannot graft {other.name} onto {self.name}: shared links {sorted(clash)}"
            )
        if joint.parent != parent_link or joint.child != other.root:
            raise DescriptionError("graft joint must go from parent_link to the other tree's root")
        return KinematicTree(
            f"{self.name}+{other.name}",
            {**self.links, **other.links},
            [*self.joints, joint, *other.joints],
        )

    def forward_kinematics(self, q: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """T_root_link for every link at joint positions ``q`` (missing joints at 0). Revolute only."""
        q = q or {}
        T = {self.root: np.eye(4)}
        for j in self.depth_first_joints():
            T_pj = T[j.parent] @ j.T_parent_child
            if j.type in ("revolute", "continuous"):
                T_pj = T_pj @ make_transform(
                    axis_angle_to_matrix(np.asarray(j.axis, float), q.get(j.name, 0.0))
                )
            elif j.type == "prismatic":
                T_pj = T_pj @ make_transform(p=np.asarray(j.axis, float) * q.get(j.name, 0.0))
            T[j.child] = T_pj
        return T
