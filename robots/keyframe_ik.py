"""Damped least-squares IK on the simulated rig, for scripted keyframes (demos, tests, task resets).

This is deliberately small: it solves a wrist pose for one arm on a *copy* of the MuJoCo state, so the
running simulation is untouched. Live teleoperation uses ``retarget/`` (PlaCo/Pinocchio) instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robots.layout import ARM_SLICES, JOINT_NAMES, joint_limits
from robots.mjcf_scene import wrist_site
from robots.sharpa_wave import Side


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # (56,) the input configuration with this arm's 6 joints solved
    position_error: float  # m
    rotation_error: float  # rad
    iterations: int

    @property
    def converged(self) -> bool:
        return self.position_error < 1e-3 and self.rotation_error < 1e-2


def solve_wrist_pose(
    model: mujoco.MjModel,
    q_init: np.ndarray,
    side: Side,
    p_base_wrist: np.ndarray,
    R_base_wrist: np.ndarray,
    *,
    iterations: int = 200,
    damping: float = 1e-3,
    max_step: float = 0.2,
) -> IKResult:
    """Arm joints that put ``<side>_wrist`` at the target pose, starting from ``q_init`` (56-vector)."""
    data = mujoco.MjData(model)
    jids = [model.joint(n).id for n in JOINT_NAMES]
    qadr = np.array([model.jnt_qposadr[j] for j in jids])
    vadr = np.array([model.jnt_dofadr[j] for j in jids])
    arm = ARM_SLICES[side]
    cols = vadr[arm]
    lim = joint_limits()
    q = np.asarray(q_init, float).copy()
    site = model.site(wrist_site(side)).id
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    err_p = err_r = np.inf
    it = 0
    for it in range(1, iterations + 1):  # noqa: B007  (reported in the result)
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        p = data.site_xpos[site]
        R = data.site_xmat[site].reshape(3, 3)
        e_p = p_base_wrist - p
        R_err = R_base_wrist @ R.T
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R_err.ravel())
        e_r = np.zeros(3)
        mujoco.mju_quat2Vel(e_r, quat, 1.0)
        err_p, err_r = float(np.linalg.norm(e_p)), float(np.linalg.norm(e_r))
        if err_p < 1e-4 and err_r < 1e-3:
            break
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        J = np.vstack([jacp[:, cols], jacr[:, cols]])
        e = np.concatenate([e_p, e_r])
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
        norm = np.linalg.norm(dq)
        if norm > max_step:
            dq *= max_step / norm
        q[arm] = np.clip(q[arm] + dq, lim.lower[arm], lim.upper[arm])
    return IKResult(q, err_p, err_r, it)
