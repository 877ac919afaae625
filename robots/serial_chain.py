"""A serial chain cut from a kinematic tree, for forward kinematics inside a servo loop.

``KinematicTree.forward_kinematics`` walks every link through dictionaries (hundreds of microseconds);
a servo thread at 500 Hz needs one tip pose per tick, so the chain's fixed transforms and axes are
precomputed once and the pose is a product of small matrices.
"""

from __future__ import annotations

import numpy as np

from robots.errors import DescriptionError
from robots.kinematic_tree import KinematicTree


class SerialChain:
    """root -> tip, with the actuated joints in order; ``fk(q)`` returns ``T_root_tip``."""

    def __init__(self, tree: KinematicTree, tip: str):
        steps: list[tuple[np.ndarray, np.ndarray | None]] = []
        names: list[str] = []
        link = tip
        while link != tree.root:
            j = tree.parent_joint(link)
            if j is None:
                raise DescriptionError(f"link {tip!r} is not below {tree.root!r}")
            if j.type not in ("revolute", "continuous", "fixed"):
                raise DescriptionError(
                    f"SerialChain supports revolute and fixed joints, {j.name} is {j.type}"
                )
            axis = np.asarray(j.axis, float) / np.linalg.norm(j.axis) if j.type != "fixed" else None
            steps.append((j.T_parent_child, axis))
            if axis is not None:
                names.append(j.name)
            link = j.parent
        self.steps = steps[::-1]
        self.joint_names = tuple(names[::-1])

    def fk(self, q: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        i = 0
        for T_fixed, axis in self.steps:
            T = T @ T_fixed
            if axis is not None:
                c, s = np.cos(q[i]), np.sin(q[i])
                K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
                R = np.eye(3) + s * K + (1 - c) * (K @ K)
                T[:3, :3] = T[:3, :3] @ R
                i += 1
        return T
