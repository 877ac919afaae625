"""``OperatorFrame``: what the teleoperation station knows about the operator at one instant.

Defined here, in ``retarget/``, because it is the retargeter's input; device drivers in ``teleop/``
produce it. Units are SI: wrist poses in metres and (w, x, y, z) quaternions in the tracking space,
glove angles in **radians** (the Manus SDK reports degrees; drivers convert).

Glove angles, 20 per hand, in the Manus ergonomics order: thumb MCPSpread, MCPStretch, PIPStretch,
DIPStretch, then for index, middle, ring and pinky: Spread, MCPStretch, PIPStretch, DIPStretch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from retarget.errors import OperatorFrameError

SIDES = ("left", "right")
GLOVE_ANGLE_NAMES: tuple[str, ...] = (
    "thumb_MCPSpread", "thumb_MCPStretch", "thumb_PIPStretch", "thumb_DIPStretch",
    "index_Spread", "index_MCPStretch", "index_PIPStretch", "index_DIPStretch",
    "middle_Spread", "middle_MCPStretch", "middle_PIPStretch", "middle_DIPStretch",
    "ring_Spread", "ring_MCPStretch", "ring_PIPStretch", "ring_DIPStretch",
    "pinky_Spread", "pinky_MCPStretch", "pinky_PIPStretch", "pinky_DIPStretch",
)  # fmt: skip
N_GLOVE = len(GLOVE_ANGLE_NAMES)
_SIDE_SET = frozenset(SIDES)


@dataclass
class OperatorFrame:
    """The latest operator state per side. Missing parts are ``None`` and count as invalid."""

    t_ns: int  # when this frame was assembled, time.monotonic_ns() of this host
    wrist_pose: dict[str, np.ndarray | None] = field(default_factory=lambda: dict.fromkeys(SIDES))
    # side -> (7,) tracker pose in tracking space (xyz, wxyz), already offset to the operator's wrist
    wrist_t_ns: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(SIDES, 0)
    )  # sample receipt times
    wrist_valid: dict[str, bool] = field(default_factory=lambda: dict.fromkeys(SIDES, False))  # tracking OK
    glove: dict[str, np.ndarray | None] = field(
        default_factory=lambda: dict.fromkeys(SIDES)
    )  # side -> (20,) rad
    glove_t_ns: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SIDES, 0))
    glove_valid: dict[str, bool] = field(
        default_factory=lambda: dict.fromkeys(SIDES, False)
    )  # glove worn, data OK
    engaged: bool = True  # the operator's clutch (pedal or key): motion maps to the robot only while engaged

    def validate(self) -> OperatorFrame:
        """Raise :class:`OperatorFrameError` naming the part whose shape or side is wrong."""
        parts = (
            ("wrist_pose", self.wrist_pose), ("wrist_t_ns", self.wrist_t_ns),
            ("wrist_valid", self.wrist_valid), ("glove", self.glove),
            ("glove_t_ns", self.glove_t_ns), ("glove_valid", self.glove_valid),
        )  # fmt: skip
        for name, d in parts:
            if not d.keys() <= _SIDE_SET:
                raise OperatorFrameError(f"{name} has unknown sides {sorted(set(d) - _SIDE_SET)}")
        for side in SIDES:
            pose = self.wrist_pose.get(side)
            if pose is not None and np.shape(pose) != (7,):
                raise OperatorFrameError(f"wrist_pose[{side!r}] must have shape (7,), got {np.shape(pose)}")
            glove = self.glove.get(side)
            if glove is not None and np.shape(glove) != (N_GLOVE,):
                raise OperatorFrameError(
                    f"glove[{side!r}] must have shape ({N_GLOVE},), got {np.shape(glove)}"
                )
        return self
