from __future__ import annotations

import numpy as np
import pytest

from robots.joint_trajectory import JointTrajectory
from robots.keyframe_ik import solve_wrist_pose
from robots.rig_description import home_configuration
from robots.rotations import quat_to_matrix


def test_min_jerk_hits_keyframes_and_holds_at_ends():
    a, b = np.zeros(56), np.ones(56)
    traj = JointTrajectory.from_segments(a, [(2.0, b)])
    np.testing.assert_allclose(traj.at(-1.0), a)
    np.testing.assert_allclose(traj.at(1.0), 0.5 * b)
    np.testing.assert_allclose(traj.at(2.0), b)
    np.testing.assert_allclose(traj.at(9.0), b)
    # zero velocity at the keyframes
    eps = 1e-4
    assert np.abs(traj.at(eps) - a).max() < 1e-9


def test_bad_trajectories_are_rejected():
    with pytest.raises(ValueError, match="increase strictly"):
        JointTrajectory(np.array([0.0, 1.0, 1.0]), np.zeros((3, 56)))
    with pytest.raises(ValueError, match="shape"):
        JointTrajectory(np.array([0.0, 1.0]), np.zeros((2, 12)))


def test_keyframe_ik_reaches_a_wrist_pose(sim_rig):
    sim_rig.reset(0)
    obs = sim_rig.observe()
    pose = obs.pose_base_wrist["right"]
    target_p = pose[:3] + [0.05, 0.04, -0.08]
    target_R = quat_to_matrix(pose[3:])
    res = solve_wrist_pose(sim_rig.model, home_configuration(), "right", target_p, target_R)
    assert res.converged, (res.position_error, res.rotation_error)
    np.testing.assert_array_equal(res.q[:6], home_configuration()[:6])  # the left arm is untouched
    sim_rig.set_joint_positions(res.q)
    np.testing.assert_allclose(sim_rig.observe().pose_base_wrist["right"][:3], target_p, atol=1e-3)
