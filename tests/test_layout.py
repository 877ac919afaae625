"""The 56-vector: names, slices and limits defined once, and lined up with MuJoCo."""

from __future__ import annotations

import numpy as np
import pytest

from robots import layout
from robots.errors import CommandError
from robots.sharpa_wave import HAND_JOINTS
from robots.ur5 import ARM_JOINTS


def test_slices_and_names_follow_design():
    names = layout.JOINT_NAMES
    assert len(names) == layout.DIM == 56
    assert names[layout.LEFT_ARM] == tuple(f"left_{n}" for n in ARM_JOINTS)
    assert names[layout.RIGHT_ARM] == tuple(f"right_{n}" for n in ARM_JOINTS)
    assert names[layout.LEFT_HAND] == tuple(f"left_{n}" for n in HAND_JOINTS)
    assert names[layout.RIGHT_HAND] == tuple(f"right_{n}" for n in HAND_JOINTS)
    assert names[12] == "left_thumb_CMC_FE" and names[55] == "right_pinky_DIP"
    assert len(set(names)) == 56


def test_names_line_up_with_mujoco_actuators_and_joints(sim_rig):
    m = sim_rig.model
    assert [m.actuator(i).name for i in range(m.nu)] == list(layout.JOINT_NAMES)
    for i, name in enumerate(layout.JOINT_NAMES):
        act = m.actuator(i)
        assert m.joint(int(act.trnid[0])).name == name
        jnt = m.joint(name)
        lim = layout.joint_limits()
        np.testing.assert_allclose(jnt.range, [lim.lower[i], lim.upper[i]])
        np.testing.assert_allclose(act.ctrlrange, [lim.lower[i], lim.upper[i]])


def test_limits_are_sane():
    lim = layout.joint_limits()
    assert np.all(lim.lower < lim.upper)
    assert np.all(lim.velocity > 0)
    np.testing.assert_allclose(lim.upper[layout.LEFT_HAND], lim.upper[layout.RIGHT_HAND])
    assert lim.upper[layout.index_of("left_elbow")] == pytest.approx(np.pi)


def test_as_vector_errors_name_the_problem():
    with pytest.raises(CommandError, match=r"shape \(56,\), got \(55,\)"):
        layout.as_vector(np.zeros(55))
    v = np.zeros(56)
    v[40] = np.nan
    with pytest.raises(CommandError, match=layout.JOINT_NAMES[40]):
        layout.as_vector(v)
    with pytest.raises(CommandError, match="unknown joint"):
        layout.index_of("left_knee")
