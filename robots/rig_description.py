"""Where everything sits on the bimanual rig: arm bases, hand mounts, cameras, table.

The rig base frame (the world frame of the simulation) has its origin on the table surface midway
between the two arm bases, x pointing away from the robot across the table, y to the robot's left,
z up. Every pose the toolkit records ("wrist poses in the rig base frame") is in this frame.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robots.errors import DescriptionError
from robots.kinematic_tree import Joint, KinematicTree
from robots.layout import ARM_SLICES, DIM, HAND_SLICES
from robots.rotations import make_transform, matrix_to_quat, rpy_to_matrix
from robots.sharpa_wave import SIDES, Side, root_link, sharpa_wave_hand
from robots.ur5 import BASE_LINK, TOOL_LINK, ur5_arm

# A bent, non-singular home: hands 0.2 m above the table, fingers down, palms facing +x.
# The left shoulder pan mirrors the UR5's 0.109 m shoulder offset so both hands sit symmetric.
HOME_ARM = {
    "left": (-0.678, -2.0, 1.9, -1.5, -1.5708, -1.5708),
    "right": (0.0, -2.0, 1.9, -1.5, -1.5708, -1.5708),
}


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera fixed to a body (``"world"`` for the head camera)."""

    name: str  # head | left_wrist | right_wrist
    body: str  # body (link) the camera is fixed to
    pos: tuple[float, float, float]  # camera origin in the body frame, m
    forward: tuple[float, float, float]  # viewing direction in the body frame
    up: tuple[float, float, float]  # image-up direction in the body frame (orthogonalized)
    fovy_deg: float  # vertical field of view

    def quat(self) -> np.ndarray:
        """MuJoCo camera orientation (w, x, y, z): the camera looks along its -z with +y up."""
        f = np.asarray(self.forward, float)
        f /= np.linalg.norm(f)
        u = np.asarray(self.up, float)
        u = u - f * (u @ f)
        if np.linalg.norm(u) < 1e-9:
            raise DescriptionError(f"camera {self.name!r}: up is parallel to forward")
        u /= np.linalg.norm(u)
        z = -f
        x = np.cross(u, z)
        return matrix_to_quat(np.stack([x, u, z], axis=1))


def _default_cameras() -> tuple[CameraSpec, ...]:
    # Wrist cameras ride under each wrist on the palm side (+x in the flange frame; palms face +x),
    # looking along the fingers, tilted 15 degrees away from the palm: what a hand is about to grasp
    # sits in the middle of the view, the fingertips near its top edge.
    tilt = np.deg2rad(15.0)
    fwd = (float(np.sin(tilt)), 0.0, float(np.cos(tilt)))
    # The head camera looks down steeply from above the shoulders at the shared workspace (x 0.35-0.75,
    # y -0.4..0.4 m in the rig base frame), so reaching arms hide less of it.
    return (
        CameraSpec("head", "world", (0.05, 0.0, 1.35), (0.45, 0.0, -1.30), (1.0, 0.0, 0.0), 42.0),
        CameraSpec("left_wrist", root_link("left"), (0.05, 0.0, -0.02), fwd, (-1.0, 0.0, 0.0), 75.0),
        CameraSpec("right_wrist", root_link("right"), (0.05, 0.0, -0.02), fwd, (-1.0, 0.0, 0.0), 75.0),
    )


@dataclass(frozen=True)
class RigDescription:
    """The rig's geometry. Defaults describe the lab rig of the paper, simulated."""

    arm_base_xyz: dict[str, tuple[float, float, float]] = field(
        default_factory=lambda: {"left": (0.0, 0.30, 0.0), "right": (0.0, -0.30, 0.0)}
    )  # each UR5 base_link origin in the rig base frame, m
    arm_base_rpy: dict[str, tuple[float, float, float]] = field(
        default_factory=lambda: {"left": (0.0, 0.0, 0.0), "right": (0.0, 0.0, 0.0)}
    )  # each UR5 base_link orientation, URDF roll-pitch-yaw, rad
    hand_mount_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # hand flange in UR tool0, rad
    table_size: tuple[float, float, float] = (1.1, 1.4, 0.75)  # x, y extent and height of the table, m
    table_center_x: float = 0.35  # table centre along x, m
    cameras: tuple[CameraSpec, ...] = field(default_factory=_default_cameras)
    hand_model_dir: Path | None = None  # the vendor's SharpaWave folder; None = generated hand

    def __post_init__(self) -> None:
        for name, d in (("arm_base_xyz", self.arm_base_xyz), ("arm_base_rpy", self.arm_base_rpy)):
            if set(d) != set(SIDES):
                raise DescriptionError(f"{name} must have keys 'left' and 'right', got {sorted(d)}")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise DescriptionError(f"camera names must be unique, got {names}")
        if self.hand_model_dir is not None and not Path(self.hand_model_dir).is_dir():
            raise DescriptionError(f"hand_model_dir {str(self.hand_model_dir)!r} is not a folder")

    def with_official_hand(self, path: str | Path) -> RigDescription:
        return dataclasses.replace(self, hand_model_dir=Path(path))

    def T_base_armbase(self, side: Side) -> np.ndarray:
        """The UR5 base_link in the rig base frame."""
        return make_transform(rpy_to_matrix(self.arm_base_rpy[side]), np.asarray(self.arm_base_xyz[side]))

    def arm_hand_tree(self, side: Side) -> KinematicTree:
        """One arm with its hand bolted to tool0: links and joints prefixed with the side."""
        arm = ur5_arm(f"{side}_")
        hand = sharpa_wave_hand(side, self.hand_model_dir)
        mount = Joint(
            f"{side}_hand_mount",
            "fixed",
            f"{side}_{TOOL_LINK}",
            hand.root,
            (0.0, 0.0, 0.0),
            self.hand_mount_rpy,
        )
        return arm.graft(hand, f"{side}_{TOOL_LINK}", mount)

    def arm_wrist_tree(self, side: Side) -> KinematicTree:
        """One arm up to the hand's flange frame (no finger joints), kinematics only: for wrist IK."""
        arm = ur5_arm(f"{side}_").without_shapes()
        flange = root_link(side)
        hand = sharpa_wave_hand(side, self.hand_model_dir)
        stub = KinematicTree(
            f"{side}_flange", {flange: dataclasses.replace(hand.links[flange], collisions=(), visuals=())}
        )
        mount = Joint(
            f"{side}_hand_mount", "fixed", f"{side}_{TOOL_LINK}", flange, (0.0, 0.0, 0.0), self.hand_mount_rpy
        )
        return arm.graft(stub, f"{side}_{TOOL_LINK}", mount)

    def arm_base_link(self, side: Side) -> str:
        return f"{side}_{BASE_LINK}"


def home_configuration() -> np.ndarray:
    """The rig's home pose in the 56-vector layout: arms bent, hands open."""
    q = np.zeros(DIM)
    for side in SIDES:
        q[ARM_SLICES[side]] = HOME_ARM[side]
        q[HAND_SLICES[side]] = 0.0
    return q
