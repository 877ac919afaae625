"""The UR5 arm, from the example-robot-data package (URDF with STL collision meshes).

example-robot-data ships only files, under ``<site-packages>/cmeel.prefix/share``; Pinocchio wants that
folder as ``package_dirs`` and PlaCo as ``ROS_PACKAGE_PATH``.
"""

from __future__ import annotations

import functools
import sysconfig
from pathlib import Path

from robots.errors import DescriptionError
from robots.kinematic_tree import KinematicTree
from robots.urdf_io import read_urdf

# UR joint names in DESIGN.md order, without the side prefix.
ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
BASE_LINK = "base_link"
TOOL_LINK = "tool0"
_URDF_REL = Path("example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")


@functools.cache
def ur5_package_dir() -> Path:
    """The ``share`` folder that holds example-robot-data (the ROS package root)."""
    candidates = [Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share"]
    for c in candidates:
        if (c / _URDF_REL).is_file():
            return c
    raise DescriptionError(
        f"UR5 URDF not found at {candidates[0] / _URDF_REL}; install the 'example-robot-data' package"
    )


def ur5_urdf_path() -> Path:
    return ur5_package_dir() / _URDF_REL


@functools.cache
def _ur5_raw() -> KinematicTree:
    return read_urdf(ur5_urdf_path(), package_dirs=[ur5_package_dir()])


def ur5_arm(prefix: str = "") -> KinematicTree:
    """The arm from ``base_link`` to ``tool0``, links prefixed and joints named ``<prefix><joint>``.

    The URDF's ``world`` link, its ``base`` (controller) frame and ``ee_link`` are dropped; tool0 is the
    flange frame the hand bolts to (z out of the flange).
    """
    raw = _ur5_raw()
    keep: set[str] = set()
    link = TOOL_LINK
    while link != BASE_LINK:
        j = raw.parent_joint(link)
        if j is None:
            raise DescriptionError(f"UR5 URDF: {TOOL_LINK} is not below {BASE_LINK}")
        keep.add(j.name)
        link = j.parent
    joints = [j for j in raw.joints if j.name in keep]
    wanted = {BASE_LINK} | {j.child for j in joints}
    # in the URDF's order, not a set's: a set's order changes with the process's hash seed, and so would
    # the compiled model's body order and with it the simulation's floating-point results
    links = {n: link for n, link in raw.links.items() if n in wanted}
    sub = KinematicTree("ur5", links, joints)
    joint_map = {j.name: f"{prefix}{j.name}" for j in joints}  # fixed joints too: names must be unique
    joint_map.update({f"{n}_joint": f"{prefix}{n}" for n in ARM_JOINTS})
    link_map = {n: f"{prefix}{n}" for n in links}
    renamed = sub.renamed(link_map, joint_map, name=f"{prefix}ur5")
    names = renamed.actuated_joint_names
    if names != [f"{prefix}{n}" for n in ARM_JOINTS]:
        raise DescriptionError(f"UR5 URDF joints {names} do not match the expected {ARM_JOINTS}")
    return renamed
