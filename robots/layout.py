"""The 56-vector: the one joint layout of state and actions everywhere in the toolkit.

| slice | what                  |
|-------|-----------------------|
| 0:6   | left UR5              |
| 6:12  | right UR5             |
| 12:34 | left SharpaWave hand  |
| 34:56 | right SharpaWave hand |

Names are ``<side>_<joint>`` (``left_shoulder_pan``, ``right_index_PIP``); limits come from the robot
descriptions (the UR5 URDF, the SharpaWave numbers), so they are defined once, here.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from robots.errors import CommandError
from robots.sharpa_wave import HAND_JOINTS, SIDES, Side, generated_hand
from robots.ur5 import ARM_JOINTS, ur5_arm

DIM = 56
LEFT_ARM = slice(0, 6)
RIGHT_ARM = slice(6, 12)
LEFT_HAND = slice(12, 34)
RIGHT_HAND = slice(34, 56)
ARMS = slice(0, 12)  # the Refiner's arm_action slot
HANDS = slice(12, 56)

ARM_SLICES: dict[Side, slice] = {"left": LEFT_ARM, "right": RIGHT_ARM}
HAND_SLICES: dict[Side, slice] = {"left": LEFT_HAND, "right": RIGHT_HAND}

JOINT_NAMES: tuple[str, ...] = (
    *(f"left_{n}" for n in ARM_JOINTS),
    *(f"right_{n}" for n in ARM_JOINTS),
    *(f"left_{n}" for n in HAND_JOINTS),
    *(f"right_{n}" for n in HAND_JOINTS),
)
assert len(JOINT_NAMES) == DIM


@dataclass(frozen=True)
class JointLimits:
    """Position and velocity limits in the 56-vector layout."""

    lower: np.ndarray  # (56,) rad
    upper: np.ndarray  # (56,) rad
    velocity: np.ndarray  # (56,) rad/s, the descriptions' rated maxima

    def clip(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)

    def contains(self, q: np.ndarray, tol: float = 0.0) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))


@functools.cache
def joint_limits() -> JointLimits:
    """Limits of the 56 joints, read from the UR5 URDF and the SharpaWave description."""
    lower, upper, vel = np.zeros(DIM), np.zeros(DIM), np.zeros(DIM)
    for side in SIDES:
        trees = (ur5_arm(f"{side}_"), generated_hand(side))
        for tree in trees:
            for j in tree.joints:
                if j.name in JOINT_NAMES:
                    i = JOINT_NAMES.index(j.name)
                    lower[i], upper[i], vel[i] = j.lower, j.upper, j.velocity
    for arr in (lower, upper, vel):
        arr.setflags(write=False)
    return JointLimits(lower, upper, vel)


def index_of(name: str) -> int:
    """Position of a joint name in the 56-vector."""
    try:
        return JOINT_NAMES.index(name)
    except ValueError:
        raise CommandError(f"unknown joint {name!r}; expected one of the 56 names in robots.layout") from None


def as_vector(values: np.ndarray | list[float], what: str = "joint vector") -> np.ndarray:
    """Check that ``values`` is a finite 56-vector; raise :class:`CommandError` naming what is wrong."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (DIM,):
        raise CommandError(f"{what} must have shape ({DIM},), got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        names = [JOINT_NAMES[i] for i in np.flatnonzero(bad)[:6]]
        raise CommandError(f"{what} has {int(bad.sum())} non-finite values (NaN/inf), e.g. at {names}")
    return arr
