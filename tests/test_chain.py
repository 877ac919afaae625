"""Compiled chain kinematics against Pinocchio: same poses, same Jacobians, clear errors."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from retarget.chain import ChainError, KinematicChain
from robots.rig_description import RigDescription
from robots.sharpa_wave import HAND_JOINTS, fingertip_links, generated_hand
from robots.urdf_io import urdf_string


def _cases():
    desc = RigDescription()
    for side in ("left", "right"):
        model = pin.buildModelFromXML(urdf_string(desc.arm_wrist_tree(side)))
        yield model, f"{side}_hand_flange", [model.names[j] for j in range(1, model.njoints)]
        hand = pin.buildModelFromXML(urdf_string(generated_hand(side)))
        for tip in fingertip_links(side):
            yield hand, tip, [f"{side}_{n}" for n in HAND_JOINTS]


@pytest.mark.parametrize("case", list(_cases()), ids=lambda c: c[1])
def test_pose_and_jacobian_match_pinocchio(case):
    model, frame, names = case
    data = model.createData()
    chain = KinematicChain.from_model(model, frame, names)
    fid = model.getFrameId(frame)
    cols = [model.idx_vs[model.getJointId(n)] for n in chain.joints]
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(-2.0, 2.0, len(names))
        q_pin = pin.neutral(model)
        for i, n in enumerate(names):
            q_pin[model.idx_qs[model.getJointId(n)]] = q[i]
        pin.forwardKinematics(model, data, q_pin)
        T_ref = pin.updateFramePlacement(model, data, fid).homogeneous
        J_ref = pin.computeFrameJacobian(model, data, q_pin, fid, pin.LOCAL_WORLD_ALIGNED)[:, cols]
        T, J = chain.jacobian(q)
        np.testing.assert_allclose(T, T_ref, atol=1e-12)
        np.testing.assert_allclose(chain.fk(q), T_ref, atol=1e-12)
        np.testing.assert_allclose(J, J_ref, atol=1e-12)


def test_the_chain_holds_only_the_joints_on_the_way_to_the_frame():
    hand = pin.buildModelFromXML(urdf_string(generated_hand("right")))
    names = [f"right_{n}" for n in HAND_JOINTS]
    chain = KinematicChain.from_model(hand, "right_index_fingertip", names)
    assert chain.joints and all("index" in j for j in chain.joints)
    assert [names[i] for i in chain.q_index] == list(chain.joints)


def test_unknown_frames_and_missing_joints_are_named():
    hand = pin.buildModelFromXML(urdf_string(generated_hand("right")))
    names = [f"right_{n}" for n in HAND_JOINTS]
    with pytest.raises(ChainError, match="no_such_frame"):
        KinematicChain.from_model(hand, "no_such_frame", names)
    with pytest.raises(ChainError, match="right_thumb"):
        KinematicChain.from_model(hand, "right_thumb_fingertip", [n for n in names if "thumb" not in n])


def test_non_revolute_joints_are_refused_by_name():
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "slider")
    model.addFrame(pin.Frame("tool", j, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(ChainError, match=r"slider.*JointModelPX"):
        KinematicChain.from_model(model, "tool", ["slider"])
