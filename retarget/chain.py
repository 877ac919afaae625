"""``KinematicChain``: one serial chain of revolute joints, root to a frame, for compiled kinematics.

Pinocchio stays the source of truth: the chain is read from a Pinocchio model (joint placements,
joint axes, the frame's placement on its parent joint), and the tests check its forward kinematics
and Jacobian against Pinocchio's. What it adds is speed on the per-frame path. Each Pinocchio call
from Python costs microseconds of binding overhead, and a frame needs dozens of them. The kernels
here are compiled by numba and called from other compiled code (the retargeter's frame kernel), so
a whole frame's kinematics costs about as much as one binding call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import pinocchio as pin

from retarget.errors import ChainError

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class KinematicChain:
    """Joints from the model's root to ``frame``, in order; arrays shaped for the compiled kernels."""

    frame: str
    joints: tuple[str, ...]  # joint names, root first
    placements: np.ndarray  # (n, 4, 4) each joint's placement in its parent joint's frame, at q = 0
    axes: np.ndarray  # (n, 3) unit rotation axis of each joint, in its own frame
    q_index: np.ndarray  # (n,) int64, where each joint's angle sits in the caller's joint vector
    T_joint_frame: np.ndarray  # (4, 4) the frame's placement on the last joint

    @classmethod
    def from_model(cls, model: pin.Model, frame: str, joint_order: list[str]) -> KinematicChain:
        """The chain to ``frame``; ``joint_order`` is the caller's joint vector (names)."""
        if not model.existFrame(frame):
            raise ChainError(f"frame {frame!r} is not in the model")
        f = model.frames[model.getFrameId(frame)]
        path, j = [], f.parentJoint
        while j > 0:
            path.append(j)
            j = model.parents[j]
        path.reverse()
        placements, axes, names = [], [], []
        for j in path:
            jm, name = model.joints[j], model.names[j]
            kind = jm.shortname()
            if kind in _AXES:
                axis = np.array(_AXES[kind])
            elif kind == "JointModelRevoluteUnaligned":
                axis = np.asarray(jm.extract().axis, dtype=float)
            else:
                raise ChainError(f"joint {name!r} on the way to {frame!r} is a {kind}; only revolute joints")
            if name not in joint_order:
                raise ChainError(f"joint {name!r} on the way to {frame!r} is not in the joint vector")
            placements.append(model.jointPlacements[j].homogeneous)
            axes.append(axis / np.linalg.norm(axis))
            names.append(name)
        return cls(
            frame=frame,
            joints=tuple(names),
            placements=np.ascontiguousarray(placements, dtype=float).reshape(-1, 4, 4),
            axes=np.ascontiguousarray(axes, dtype=float).reshape(-1, 3),
            q_index=np.array([joint_order.index(n) for n in names], dtype=np.int64),
            T_joint_frame=np.ascontiguousarray(f.placement.homogeneous),
        )

    def fk(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) pose of the frame in the model's root frame, at the caller's joint vector ``q``."""
        T = np.empty((4, 4))
        chain_fk(self.placements, self.axes, self.q_index, self.T_joint_frame, np.asarray(q, float), T)
        return T

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pose (4, 4), Jacobian (6, n)): linear rows first, root-frame axes, at the frame's origin."""
        T, J = np.empty((4, 4)), np.empty((6, len(self.joints)))
        chain_jacobian(
            self.placements, self.axes, self.q_index, self.T_joint_frame, np.asarray(q, float), T, J
        )
        return T, J


@numba.njit(cache=True, inline="always")
def _axis_rotation(a: np.ndarray, angle: float, R: np.ndarray) -> None:
    """R = rotation by ``angle`` about the unit axis ``a`` (Rodrigues)."""
    c, s = np.cos(angle), np.sin(angle)
    v = 1.0 - c
    x, y, z = a[0], a[1], a[2]
    R[0, 0], R[0, 1], R[0, 2] = c + x * x * v, x * y * v - z * s, x * z * v + y * s
    R[1, 0], R[1, 1], R[1, 2] = x * y * v + z * s, c + y * y * v, y * z * v - x * s
    R[2, 0], R[2, 1], R[2, 2] = x * z * v - y * s, y * z * v + x * s, c + z * z * v


@numba.njit(cache=True)
def _walk(placements, axes, q_index, q, T, origins, z_axes) -> None:
    """Pose after the last joint in T; each joint's world origin and axis, if arrays are given."""
    R = np.empty((3, 3))
    tmp = np.empty((4, 4))
    T[:] = 0.0
    for i in range(4):
        T[i, i] = 1.0
    for k in range(placements.shape[0]):
        rigid_product(T, placements[k], tmp)
        _axis_rotation(axes[k], q[q_index[k]], R)
        for r in range(3):  # T = tmp @ Rot(axis, q)
            for c in range(3):
                T[r, c] = tmp[r, 0] * R[0, c] + tmp[r, 1] * R[1, c] + tmp[r, 2] * R[2, c]
            T[r, 3] = tmp[r, 3]
        if origins.shape[0] > 0:
            a = axes[k]
            for r in range(3):
                origins[k, r] = T[r, 3]
                z_axes[k, r] = T[r, 0] * a[0] + T[r, 1] * a[1] + T[r, 2] * a[2]


@numba.njit(cache=True)
def rigid_product(A, B, out) -> None:
    """out = A @ B for 4x4 rigid transforms (the last row is taken as 0 0 0 1)."""
    for r in range(3):
        for c in range(4):
            out[r, c] = (
                A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c] + (A[r, 3] if c == 3 else 0.0)
            )
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@numba.njit(cache=True)
def chain_fk(placements, axes, q_index, T_joint_frame, q, T_out) -> None:
    """T_out = pose of the chain's frame at joint vector ``q``."""
    T = np.empty((4, 4))
    none = np.empty((0, 3))
    _walk(placements, axes, q_index, q, T, none, none)
    rigid_product(T, T_joint_frame, T_out)


@numba.njit(cache=True)
def chain_jacobian(placements, axes, q_index, T_joint_frame, q, T_out, J_out) -> None:
    """T_out = frame pose; J_out (6, n) = d(frame origin velocity; angular velocity)/dq, root axes."""
    n = placements.shape[0]
    T = np.empty((4, 4))
    origins, z_axes = np.empty((n, 3)), np.empty((n, 3))
    _walk(placements, axes, q_index, q, T, origins, z_axes)
    rigid_product(T, T_joint_frame, T_out)
    px, py, pz = T_out[0, 3], T_out[1, 3], T_out[2, 3]
    for k in range(n):
        zx, zy, zz = z_axes[k, 0], z_axes[k, 1], z_axes[k, 2]
        dx, dy, dz = px - origins[k, 0], py - origins[k, 1], pz - origins[k, 2]
        J_out[0, k] = zy * dz - zz * dy
        J_out[1, k] = zz * dx - zx * dz
        J_out[2, k] = zx * dy - zy * dx
        J_out[3, k], J_out[4, k], J_out[5, k] = zx, zy, zz
