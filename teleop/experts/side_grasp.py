"""A wrapping side grasp of an upright, round object, for either hand and from any direction.

The Stack Cup expert's grasp — palm against the object's side, fingers wrapped around it, thumb up —
works the same from any approach direction and, mirrored, for the left hand: only the wrist pose
relative to the object changes. ``yaw`` turns the approach about the vertical: at 0 the palm faces +x
and the fingers point away from the robot's midline (-y for the right hand, +y for the left); at
+pi/2 (right hand) or -pi/2 (left hand) the hand comes from behind, fingers pointing away from the
robot (+x), palm facing the midline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.errors import ConfigError
from robots.sharpa_wave import Side

# Wrist orientation of the yaw-0 grasp: palm normal (+x_hand) along +x, thumb up. The right thumb sits
# on +y_hand, the left one on -y_hand (the left hand is the mirror image).
R_SIDE = {
    "right": np.stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], axis=1),
    "left": np.stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], axis=1),
}
PALM_TO_AXIS = 0.062  # palm (wrist) behind the axis of a 37 mm radius object, m
FINGER_REACH = 0.125  # wrist beside the object's axis along the fingers, m
REF_RADIUS = 0.0372  # the object radius the two distances above were tuned for, m


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SideGrasp:
    """Where the wrist goes to wrap ``side``'s hand around an upright object of ``radius``."""

    side: Side
    yaw: float = 0.0  # approach direction about the vertical, rad (see the module docstring)
    radius: float = REF_RADIUS  # the object's radius at the grasp height, m
    height: float = 0.065  # wrist above the object's bottom, m

    def __post_init__(self) -> None:
        if self.side not in R_SIDE:
            raise ConfigError(f"side must be 'left' or 'right', got {self.side!r}")
        if not 0.015 <= self.radius <= 0.06:
            raise ConfigError(f"radius must be in [0.015, 0.06] m for this hand, got {self.radius}")

    @property
    def R_base_wrist(self) -> np.ndarray:
        return rot_z(self.yaw) @ R_SIDE[self.side]

    @property
    def approach(self) -> np.ndarray:
        """Unit direction the palm moves in to meet the object (the palm normal)."""
        return self.R_base_wrist[:, 0].copy()

    def wrist_offset(self) -> np.ndarray:
        """Wrist position minus the object's bottom centre, in the rig base frame."""
        finger_sign = -1.0 if self.side == "right" else 1.0
        palm = PALM_TO_AXIS + (self.radius - REF_RADIUS)
        return rot_z(self.yaw) @ np.array([-palm, -finger_sign * FINGER_REACH, self.height])

    def T_base_wrist(self, p_object: np.ndarray, back: float = 0.0, up: float = 0.0) -> np.ndarray:
        """Wrist pose for an object at ``p_object``, backed off by ``back``, raised by ``up``."""
        T = np.eye(4)
        T[:3, :3] = self.R_base_wrist
        T[:3, 3] = np.asarray(p_object, float) + self.wrist_offset() - back * self.approach + [0, 0, up]
        return T


def pose(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def align_z(R_base_obj: np.ndarray, z_wanted=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``R_base_obj`` turned by the smallest rotation that puts its z axis along ``z_wanted``.

    With the default the object stands upright and keeps its yaw.
    """
    z, w = R_base_obj[:, 2], np.asarray(z_wanted, float) / np.linalg.norm(z_wanted)
    axis = np.cross(z, w)
    s, c = np.linalg.norm(axis), float(z @ w)
    if s < 1e-9:
        if c > 0:
            return R_base_obj.copy()
        raise ConfigError("the object's axis points opposite to the wanted one: no unique turn")
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return (np.eye(3) + s * K + (1 - c) * K @ K) @ R_base_obj


def wrist_for_object(T_base_obj: np.ndarray, T_wrist_obj: np.ndarray) -> np.ndarray:
    """The wrist pose that puts a held object (held at ``T_wrist_obj``) at ``T_base_obj``."""
    return T_base_obj @ np.linalg.inv(T_wrist_obj)
