"""URDF reading and writing round-trips the kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from robots.errors import DescriptionError
from robots.sharpa_wave import generated_hand
from robots.ur5 import ur5_arm, ur5_urdf_path
from robots.urdf_io import read_urdf, write_urdf


def test_round_trip_keeps_joints_and_fk(tmp_path):
    tree = generated_hand("left")
    back = read_urdf(write_urdf(tree, tmp_path / "hand.urdf"))
    assert [j.name for j in back.joints] == [j.name for j in tree.joints]
    q = {n: 0.3 for n in tree.actuated_joint_names}
    fk_a, fk_b = tree.forward_kinematics(q), back.forward_kinematics(q)
    for link in tree.links:
        np.testing.assert_allclose(fk_a[link], fk_b[link], atol=1e-9)


def test_ur5_comes_from_example_robot_data():
    assert ur5_urdf_path().is_file()
    arm = ur5_arm("right_")
    assert arm.root == "right_base_link" and "right_tool0" in arm.links
    meshes = [s.mesh_file for link in arm.links.values() for s in link.collisions if s.kind == "mesh"]
    assert meshes and all(m.endswith(".stl") for m in meshes)


def test_bad_urdf_files_give_clear_errors(tmp_path):
    with pytest.raises(DescriptionError, match="does not exist"):
        read_urdf(tmp_path / "missing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='a'>")
    with pytest.raises(DescriptionError, match="not valid XML"):
        read_urdf(bad)
    orphan = tmp_path / "orphan.urdf"
    orphan.write_text(
        "<robot name='r'><link name='a'/><joint name='j' type='fixed'><parent link='a'/>"
        "<child link='b'/></joint></robot>"
    )
    with pytest.raises(DescriptionError, match="unknown link 'b'"):
        read_urdf(orphan)
    mesh = tmp_path / "mesh.urdf"
    mesh.write_text(
        "<robot name='r'><link name='a'><collision><geometry><mesh filename='package://nope/x.stl'/>"
        "</geometry></collision></link></robot>"
    )
    with pytest.raises(DescriptionError, match=r"package://nope/x\.stl"):
        read_urdf(mesh)
