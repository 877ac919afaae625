"""The SharpaWave 22-DoF hand, left and right.

By default the hand is generated in code from the numbers in :mod:`robots.sharpa_wave_data` (read
from the vendor's official URDF): the same links, joint names, axes, ranges and offsets, with box and
capsule collision shapes fitted to the official collision meshes — fast to simulate and available on a
fresh machine. Given the folder of the official model (``official_dir``), the official
``<side>_sharpa_wave_with_flange.urdf`` is loaded instead, meshes included.

Frames: the hand's root link is ``<side>_hand_flange`` (it bolts to the arm's tool flange); the
fingertip frames are ``<side>_<finger>_fingertip``, the vendor's IK annotation frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from robots import sharpa_wave_data
from robots.errors import DescriptionError
from robots.kinematic_tree import Inertial, Joint, KinematicTree, Link, Shape
from robots.urdf_io import read_urdf

Side = Literal["left", "right"]
SIDES: tuple[Side, Side] = ("left", "right")

FINGERS = ("thumb", "index", "middle", "ring", "pinky")

# The SharpaWave controller order (DESIGN.md), without the side prefix.
HAND_JOINTS = (
    "thumb_CMC_FE", "thumb_CMC_AA", "thumb_MCP_FE", "thumb_MCP_AA", "thumb_IP",
    "index_MCP_FE", "index_MCP_AA", "index_PIP", "index_DIP",
    "middle_MCP_FE", "middle_MCP_AA", "middle_PIP", "middle_DIP",
    "ring_MCP_FE", "ring_MCP_AA", "ring_PIP", "ring_DIP",
    "pinky_CMC", "pinky_MCP_FE", "pinky_MCP_AA", "pinky_PIP", "pinky_DIP",
)  # fmt: skip

# Joint dynamics per joint class, from the vendor's MJCF (calibrated against the real hand):
# (armature kg m^2, frictionloss N m, damping N m s/rad, position gain kp N m/rad).
_DYNAMICS = {
    "CMC_FE": (0.0032, 0.132, 4.2e-5, 6.95),
    "CMC_AA": (0.0032, 0.132, 4.2e-5, 13.2),
    "pinky_CMC": (0.00012, 0.012, 4.2e-5, 1.38),
    "MCP_FE": (0.00265, 0.07456, 2.38e-5, 4.76),
    "MCP_AA": (0.00265, 0.07456, 2.38e-5, 6.62),
    "PIP": (0.0006, 0.01276, 4.06e-6, 0.9),
    "DIP": (0.00042, 0.00378738, 1.21e-6, 0.9),
}
POSITION_DAMPRATIO = 0.9  # vendor MJCF actuators use dampratio 0.9


def joint_dynamics(joint: str) -> tuple[float, float, float, float]:
    """(armature, frictionloss, damping, kp) for a hand joint name, with or without side prefix."""
    name = joint.split("_", 1)[1] if joint.startswith(SIDES) else joint
    if name == "pinky_CMC":
        return _DYNAMICS["pinky_CMC"]
    if name.startswith("thumb_CMC"):
        return _DYNAMICS[name[len("thumb_") :]]
    if name.endswith("MCP_FE"):
        return _DYNAMICS["MCP_FE"]
    if name.endswith("MCP_AA"):
        return _DYNAMICS["MCP_AA"]
    if name.endswith(("PIP", "thumb_IP")):
        return _DYNAMICS["PIP"]
    if name.endswith("DIP"):
        return _DYNAMICS["DIP"]
    raise DescriptionError(f"not a SharpaWave joint: {joint!r}")


def _check_side(side: str) -> Side:
    if side not in SIDES:
        raise DescriptionError(f"hand side must be 'left' or 'right', got {side!r}")
    return side  # type: ignore[return-value]


def hand_joint_names(side: Side) -> list[str]:
    """The 22 joints of one hand in controller order, prefixed with the side."""
    return [f"{_check_side(side)}_{n}" for n in HAND_JOINTS]


def fingertip_links(side: Side) -> list[str]:
    return [f"{_check_side(side)}_{f}_fingertip" for f in FINGERS]


def root_link(side: Side) -> str:
    return f"{_check_side(side)}_hand_flange"


def generated_hand(side: Side) -> KinematicTree:
    """The hand built from the vendor's numbers with simple collision shapes."""
    side = _check_side(side)
    joint_rows = getattr(sharpa_wave_data, f"{side.upper()}_JOINTS")
    link_rows = getattr(sharpa_wave_data, f"{side.upper()}_LINKS")
    links: dict[str, Link] = {}
    for name, mass, com, inertia, shape in link_rows:
        cols: tuple[Shape, ...] = ()
        if shape is not None and shape[0] == "capsule":
            cols = (Shape("capsule", (shape[3],), p0=shape[1], p1=shape[2]),)
        elif shape is not None:
            cols = (Shape("box", shape[2], xyz=shape[1]),)
        links[name] = Link(name, Inertial(mass, com, inertia), cols, cols)
    joints = [
        Joint(name, typ, parent, child, xyz, rpy, axis, lo, hi, eff, vel)
        for name, typ, parent, child, xyz, rpy, axis, lo, hi, eff, vel in joint_rows
    ]
    return KinematicTree(f"{side}_sharpa_wave", links, joints)


def official_hand(side: Side, official_dir: str | Path) -> KinematicTree:
    """The vendor's own ``<side>_sharpa_wave_with_flange.urdf`` from ``official_dir`` (meshes included)."""
    side = _check_side(side)
    base = Path(official_dir)
    urdf = base / f"{side}_sharpa_wave" / f"{side}_sharpa_wave_with_flange.urdf"
    if not urdf.is_file():
        urdf = base / f"{side}_sharpa_wave_with_flange.urdf"
    if not urdf.is_file():
        raise DescriptionError(
            f"no {side}_sharpa_wave_with_flange.urdf under {str(base)!r} (give the folder that holds "
            f"{side}_sharpa_wave/, as the vendor ships it)"
        )
    tree = read_urdf(urdf, package_dirs=[urdf.parent.parent])
    missing = [n for n in hand_joint_names(side) if n not in {j.name for j in tree.joints}]
    if missing:
        raise DescriptionError(f"{urdf} lacks SharpaWave joints {missing}")
    return tree


def sharpa_wave_hand(side: Side, official_dir: str | Path | None = None) -> KinematicTree:
    """The hand description to use: official when ``official_dir`` is given, generated otherwise."""
    return official_hand(side, official_dir) if official_dir is not None else generated_hand(side)
