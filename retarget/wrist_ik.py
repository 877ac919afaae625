"""Per-arm wrist IK: target wrist pose in the rig base frame -> 6 joint positions, one step per frame.

The problem, whichever solver runs it: the hand's flange frame at a target pose (soft; position and
orientation weighted), a low-weight posture term toward the rig's home (it settles redundancy and
singular directions), joint limits, and joint-velocity limits over one control period. So a target
out of reach or through a singularity yields the nearest feasible motion at bounded joint speed,
never a jump.

Two solvers:

- ``"dls"`` (default): damped least squares with the limits as exact box constraints
  (:mod:`retarget.box_qp`), on kinematics read from the Pinocchio model (:mod:`retarget.chain`),
  compiled. It is the retargeter's per-frame path (``arm_ik_step`` is called from its frame kernel).
- ``"placo"``: PlaCo's kinematics solver with the same tasks and limits, one QP per frame. Kept as the
  reference the compiled solver is tested against, and for setups that add PlaCo tasks.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
import pinocchio as pin

from retarget.box_qp import solve_box_qp
from retarget.chain import KinematicChain, chain_fk, chain_jacobian
from retarget.rotation_kernels import rotation_log_into
from robots.errors import ConfigError
from robots.layout import ARM_SLICES, JOINT_NAMES
from robots.rig_description import RigDescription, home_configuration
from robots.sharpa_wave import Side, root_link
from robots.urdf_io import urdf_string, write_urdf

SOLVERS = ("dls", "placo")


@dataclass(frozen=True)
class WristIKConfig:
    dt: float = 1 / 30  # control period, s (velocity limits act over it)
    position_weight: float = 1.0  # frame task, position
    orientation_weight: float = 0.5  # frame task, orientation (per rad, relative to per m)
    posture_weight: float = 1e-4  # pull toward home
    velocity_scale: float = 1.0  # fraction of the rated joint velocities the IK may use
    solver: str = "dls"  # "dls" (compiled, box-constrained damped least squares) or "placo"
    iterations: int = 2  # dls: Gauss-Newton steps per frame (the velocity budget covers them all)
    damping: float = 1e-6  # dls: Levenberg-Marquardt damping on the joint step (rad^-2)

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ConfigError(f"dt must be > 0, got {self.dt}")
        if not 0 < self.velocity_scale <= 1:
            raise ConfigError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.iterations < 1:
            raise ConfigError(f"iterations must be >= 1, got {self.iterations}")
        if not self.damping > 0:
            raise ConfigError(f"damping must be > 0, got {self.damping}")


class WristIK:
    """IK of one arm: target wrist pose in the rig base frame -> 6 joint positions."""

    def __init__(
        self, side: Side, description: RigDescription | None = None, config: WristIKConfig | None = None
    ):
        self.side, self.config = side, config or WristIKConfig()
        self.desc = description or RigDescription()
        self.T_base_armbase = self.desc.T_base_armbase(side)
        self.T_armbase_base = np.linalg.inv(self.T_base_armbase)
        self.joints = list(JOINT_NAMES[ARM_SLICES[side]])
        self.frame = root_link(side)
        tree = self.desc.arm_wrist_tree(side)
        model = pin.buildModelFromXML(urdf_string(tree))
        self.chain = KinematicChain.from_model(model, self.frame, self.joints)
        ids = [model.getJointId(n) for n in self.joints]
        self.lower = np.array([model.lowerPositionLimit[model.idx_qs[j]] for j in ids])
        self.upper = np.array([model.upperPositionLimit[model.idx_qs[j]] for j in ids])
        vmax = np.array([model.velocityLimit[model.idx_vs[j]] for j in ids]) * self.config.velocity_scale
        self.step_max = vmax * self.config.dt
        self.home = home_configuration()[ARM_SLICES[side]].copy()
        c = self.config
        self.weights = np.array([c.position_weight, c.orientation_weight, c.posture_weight, c.damping])
        self._placo = self._make_placo(tree) if c.solver == "placo" else None

    def _make_placo(self, tree):
        import placo  # only the reference solver needs it

        with tempfile.TemporaryDirectory(prefix="lima_ik_") as folder:  # PlaCo reads URDF from a file
            urdf = write_urdf(tree, Path(folder) / f"{self.side}_arm_wrist.urdf")
            robot = placo.RobotWrapper(str(urdf), placo.Flags.ignore_collisions)
        if self.config.velocity_scale < 1:
            for n in self.joints:
                vmax = robot.model.velocityLimit[robot.model.idx_vs[robot.model.getJointId(n)]]
                robot.set_velocity_limit(n, vmax * self.config.velocity_scale)
        qidx = np.array([robot.model.idx_qs[robot.model.getJointId(n)] for n in self.joints])
        solver = placo.KinematicsSolver(robot)
        solver.mask_fbase(True)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(True)
        solver.dt = self.config.dt
        robot.state.q[qidx] = self.home  # state.q is a view into PlaCo's state
        robot.update_kinematics()
        task = solver.add_frame_task(self.frame, robot.get_T_world_frame(self.frame))
        task.configure("wrist", "soft", self.config.position_weight, self.config.orientation_weight)
        posture = solver.add_joints_task()
        posture.set_joints(dict(zip(self.joints, self.home, strict=True)))
        posture.configure("posture", "soft", self.config.posture_weight)
        return robot, solver, task, qidx

    def fk(self, q6: np.ndarray) -> np.ndarray:
        """T_base_wrist at arm joints ``q6``."""
        return self.T_base_armbase @ self.chain.fk(q6)

    def solve(self, T_base_target: np.ndarray, q6_start: np.ndarray) -> tuple[np.ndarray, float, float]:
        """One frame's step from ``q6_start``: (new joints, position residual m, orientation residual rad)."""
        T_arm_target = self.T_armbase_base @ T_base_target
        q0 = np.asarray(q6_start, dtype=float)
        if self._placo is None:
            q, err = np.empty(6), np.empty(2)
            ch = self.chain
            arm_ik_step(
                ch.placements, ch.axes, ch.q_index, ch.T_joint_frame, T_arm_target, q0, self.home,
                self.lower, self.upper, self.step_max, self.weights, self.config.iterations, q, err,
            )  # fmt: skip
            return q, float(err[0]), float(err[1])
        robot, solver, task, qidx = self._placo
        if not np.array_equal(robot.state.q[qidx], q0):  # warm start = last solve: skip FK
            robot.state.q[qidx] = q0
            robot.update_kinematics()
        task.T_world_frame = T_arm_target
        solver.solve(True)
        robot.update_kinematics()
        T = robot.get_T_world_frame(self.frame)
        d = T[:3, 3] - T_arm_target[:3, 3]
        cos = (float(np.einsum("ij,ij->", T[:3, :3], T_arm_target[:3, :3])) - 1.0) / 2.0
        return robot.state.q[qidx].copy(), math.sqrt(float(d @ d)), math.acos(max(-1.0, min(1.0, cos)))


@numba.njit(cache=True)
def _pose_error(T, T_target, e) -> float:
    """e (6,) = (target - position, log(R_target R^T)); returns the position error's norm."""
    R_err = np.empty((3, 3))
    for r in range(3):
        e[r] = T_target[r, 3] - T[r, 3]
        for c in range(3):
            R_err[r, c] = T_target[r, 0] * T[c, 0] + T_target[r, 1] * T[c, 1] + T_target[r, 2] * T[c, 2]
    rotation_log_into(R_err, e[3:])
    return math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])


@numba.njit(cache=True)
def arm_ik_step(
    placements, axes, q_index, T_joint_frame, T_target, q_start, q_home, lower, upper, step_max, weights,
    iterations, q_out, err_out,
) -> None:  # fmt: skip
    """q_out = joints after one frame's solve from q_start; err_out = (position m, orientation rad).

    Each Gauss-Newton step minimizes wp |J_p dq - e_p|^2 + wo |J_o dq - e_o|^2 + wpost |q + dq - home|^2
    + damping |dq|^2 within the joint limits and within ``step_max`` of ``q_start`` (the velocity
    limit over the whole frame, however many steps).
    """
    n = q_start.shape[0]
    wp, wo, wpost, damp = weights[0], weights[1], weights[2], weights[3]
    T, J, e = np.empty((4, 4)), np.empty((6, n)), np.empty(6)
    H, g, lo, hi, dq = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        q_out[i] = q_start[i]
    for _ in range(iterations):
        chain_jacobian(placements, axes, q_index, T_joint_frame, q_out, T, J)
        _pose_error(T, T_target, e)
        for i in range(n):
            for j in range(i, n):
                h = wp * (J[0, i] * J[0, j] + J[1, i] * J[1, j] + J[2, i] * J[2, j]) + wo * (
                    J[3, i] * J[3, j] + J[4, i] * J[4, j] + J[5, i] * J[5, j]
                )
                H[i, j] = H[j, i] = h
            H[i, i] += wpost + damp
            g[i] = (
                wp * (J[0, i] * e[0] + J[1, i] * e[1] + J[2, i] * e[2])
                + wo * (J[3, i] * e[3] + J[4, i] * e[4] + J[5, i] * e[5])
                + wpost * (q_home[i] - q_out[i])
            )
            lo[i] = max(lower[i], q_start[i] - step_max[i]) - q_out[i]
            hi[i] = min(upper[i], q_start[i] + step_max[i]) - q_out[i]
            dq[i] = 0.0
        solve_box_qp(H, g, lo, hi, dq)
        for i in range(n):
            q_out[i] = min(max(q_out[i] + dq[i], lower[i]), upper[i])
    chain_fk(placements, axes, q_index, T_joint_frame, q_out, T)
    err_out[0] = _pose_error(T, T_target, e)
    err_out[1] = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
