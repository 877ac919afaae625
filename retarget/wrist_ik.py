"""Per-arm wrist IK with PlaCo: one warm-started QP solve per frame.

The task: the hand's flange frame at a target pose (soft, position and orientation weighted), a
low-weight posture task toward the rig's home (it settles redundancy and singular directions), joint
limits and joint-velocity limits over one control period. So a target out of reach or through a
singularity yields the nearest feasible motion at bounded joint speed, never a jump.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import placo

from robots.layout import ARM_SLICES, JOINT_NAMES
from robots.rig_description import RigDescription, home_configuration
from robots.sharpa_wave import Side, root_link
from robots.urdf_io import write_urdf


@dataclass(frozen=True)
class WristIKConfig:
    dt: float = 1 / 30  # control period, s (velocity limits act over it)
    position_weight: float = 1.0  # frame task, position
    orientation_weight: float = 0.5  # frame task, orientation (per rad, relative to per m)
    posture_weight: float = 1e-4  # pull toward home
    velocity_scale: float = 1.0  # fraction of the rated joint velocities the IK may use

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if not 0 < self.velocity_scale <= 1:
            raise ValueError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")


class WristIK:
    """IK of one arm: target wrist pose in the rig base frame -> 6 joint positions."""

    def __init__(
        self, side: Side, description: RigDescription | None = None, config: WristIKConfig | None = None
    ):
        self.side, self.config = side, config or WristIKConfig()
        self.desc = description or RigDescription()
        self.T_base_armbase = self.desc.T_base_armbase(side)
        self.T_armbase_base = np.linalg.inv(self.T_base_armbase)
        with tempfile.TemporaryDirectory(prefix="lima_ik_") as folder:  # PlaCo reads URDF from a file
            urdf = write_urdf(self.desc.arm_wrist_tree(side), Path(folder) / f"{side}_arm_wrist.urdf")
            self.robot = placo.RobotWrapper(str(urdf), placo.Flags.ignore_collisions)
        self.joints = list(JOINT_NAMES[ARM_SLICES[side]])
        if self.config.velocity_scale < 1:
            for n in self.joints:
                vmax = self.robot.model.velocityLimit[self.robot.model.idx_vs[self.robot.model.getJointId(n)]]
                self.robot.set_velocity_limit(n, vmax * self.config.velocity_scale)
        self.frame = root_link(side)
        model = self.robot.model
        self._qidx = np.array([model.idx_qs[model.getJointId(n)] for n in self.joints])
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        self.solver.dt = self.config.dt
        home = home_configuration()[ARM_SLICES[side]]
        self.set_joints(home)
        self.task = self.solver.add_frame_task(self.frame, self.robot.get_T_world_frame(self.frame))
        self.task.configure("wrist", "soft", self.config.position_weight, self.config.orientation_weight)
        posture = self.solver.add_joints_task()
        posture.set_joints(dict(zip(self.joints, home, strict=True)))
        posture.configure("posture", "soft", self.config.posture_weight)

    def set_joints(self, q6: np.ndarray) -> None:
        self.robot.state.q[self._qidx] = q6  # state.q is a view into PlaCo's state
        self.robot.update_kinematics()

    def joints_now(self) -> np.ndarray:
        return self.robot.state.q[self._qidx].copy()

    def fk(self, q6: np.ndarray) -> np.ndarray:
        """T_base_wrist at arm joints ``q6``."""
        self.set_joints(q6)
        return self.T_base_armbase @ self.robot.get_T_world_frame(self.frame)

    def solve(self, T_base_target: np.ndarray, q6_start: np.ndarray) -> tuple[np.ndarray, float, float]:
        """One solve from ``q6_start``: (new joints, position residual m, orientation residual rad)."""
        if not np.array_equal(self.robot.state.q[self._qidx], q6_start):  # warm start = last solve: skip FK
            self.set_joints(q6_start)
        T_arm_target = self.T_armbase_base @ T_base_target
        self.task.T_world_frame = T_arm_target
        self.solver.solve(True)
        self.robot.update_kinematics()
        T = self.robot.get_T_world_frame(self.frame)
        d = T[:3, 3] - T_arm_target[:3, 3]
        cos = (float(np.einsum("ij,ij->", T[:3, :3], T_arm_target[:3, :3])) - 1.0) / 2.0
        return self.joints_now(), math.sqrt(float(d @ d)), math.acos(max(-1.0, min(1.0, cos)))
