"""Build the MuJoCo scene of the rig (MjSpec): table, two UR5 + SharpaWave arms, cameras, task objects.

Modelling choices, and why:
- Position actuators named exactly like their joints (the 56 names), ``ctrlrange`` = joint range,
  ``forcerange`` = the descriptions' effort limits. UR5 gains are stiff (a UR tracks to well under a
  degree); hand gains, damping ratio and joint armature/friction are the vendor's calibrated values.
- Robot bodies have gravity compensation (the real controllers compensate gravity too).
- Collision filtering: robot geoms (contype 1, conaffinity 2) touch objects and the table
  (contype 2, conaffinity 3) but not each other, so self-contacts never fight the position servos.
- Shadows are off by default: software rendering with shadows is many times slower (see the benchmark).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from robots.errors import ConfigError
from robots.kinematic_tree import KinematicTree, Shape
from robots.layout import JOINT_NAMES
from robots.rig_description import RigDescription
from robots.rotations import matrix_to_quat, rpy_to_matrix
from robots.sharpa_wave import FINGERS, SIDES, joint_dynamics, root_link
from robots.ur5 import ARM_JOINTS

ROBOT_CONTYPE, ROBOT_CONAFFINITY = 1, 2
WORLD_CONTYPE, WORLD_CONAFFINITY = 2, 3

# UR5 servo model per joint (shoulder_pan .. wrist_3): position gain N m/rad, reflected armature kg m^2.
UR5_KP = (2500.0, 2500.0, 1800.0, 400.0, 400.0, 300.0)
UR5_ARMATURE = (0.4, 0.4, 0.3, 0.08, 0.08, 0.05)
UR5_DAMPRATIO = 1.0
_MESH_EXTS = (".stl", ".obj", ".msh")
LIMIT_TIMECONST = 0.004  # s, joint-limit constraint time constant (MuJoCo's default 0.02 is soft)


@dataclass(frozen=True)
class SceneOptions:
    """Physics and rendering settings of the generated scene."""

    timestep: float = 0.002  # physics step, s (SimRig picks one that divides its control period)
    shadows: bool = False  # cast shadows (many times slower in software rendering)
    offscreen_size: tuple[int, int] = (640, 480)  # max render width, height the offscreen buffer allows


def wrist_site(side: str) -> str:
    return f"{side}_wrist"


def fingertip_site(side: str, finger: str) -> str:
    return f"{side}_{finger}_tip"


def _add_shape(body: mujoco.MjsBody, spec: mujoco.MjSpec, shape: Shape, *, collide: bool, rgba, name=None):
    kw: dict = {"rgba": rgba}
    if name:
        kw["name"] = name
    if shape.kind == "capsule":
        geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*shape.p0, *shape.p1], **kw)
        geom.size[0] = shape.size[0]
    else:
        geom = body.add_geom(**kw)
        geom.pos = shape.xyz
        geom.quat = matrix_to_quat(rpy_to_matrix(shape.rpy))
        if shape.kind == "box":
            geom.type, geom.size = mujoco.mjtGeom.mjGEOM_BOX, list(shape.size)
        elif shape.kind == "sphere":
            geom.type, geom.size[0] = mujoco.mjtGeom.mjGEOM_SPHERE, shape.size[0]
        elif shape.kind == "cylinder":
            geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
            geom.size[0], geom.size[1] = shape.size[0], shape.size[1]
        else:
            mesh_name = f"mesh_{abs(hash((shape.mesh_file, shape.scale))):x}"
            if spec.mesh(mesh_name) is None:
                spec.add_mesh(name=mesh_name, file=str(shape.mesh_file), scale=list(shape.scale))
            geom.type, geom.meshname = mujoco.mjtGeom.mjGEOM_MESH, mesh_name
    geom.density = 0.0  # inertia comes from the description, not the shapes
    if collide:
        geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
        geom.friction = [1.2, 0.02, 0.001]
    else:
        geom.contype = geom.conaffinity = 0
        geom.group = 1
    return geom


def add_tree(
    spec: mujoco.MjSpec, parent: mujoco.MjsBody, tree: KinematicTree, T_parent_root: np.ndarray
) -> None:
    """Add ``tree`` under ``parent`` as MuJoCo bodies (one per link, fixed joints become welds)."""
    arm_rgba, hand_rgba = [0.62, 0.66, 0.72, 1.0], [0.55, 0.58, 0.66, 1.0]

    def add_link(parent_body: mujoco.MjsBody, link_name: str, pos, quat, joint) -> None:
        link = tree.links[link_name]
        body = parent_body.add_body(name=link_name, pos=list(pos), quat=list(quat))
        body.gravcomp = 1.0
        if link.inertial is not None and link.inertial.mass > 0:
            body.mass = link.inertial.mass
            body.ipos = list(link.inertial.com)
            body.fullinertia = list(link.inertial.inertia)
            body.explicitinertial = True
        else:  # massless frames (tool0, fingertip frames) still need a valid inertia in MuJoCo
            body.mass, body.inertia, body.explicitinertial = 1e-6, [1e-10] * 3, True
        if joint is not None and joint.actuated:
            j = body.add_joint(name=joint.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(joint.axis))
            j.range = [joint.lower, joint.upper]
            j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            j.solref_limit = [LIMIT_TIMECONST, 1.0]  # stiff end stops: contact loads barely push past them
            if joint.name.split("_", 1)[1] in ARM_JOINTS:
                j.armature = UR5_ARMATURE[ARM_JOINTS.index(joint.name.split("_", 1)[1])]
            else:
                j.armature, j.frictionloss, damping, _ = joint_dynamics(joint.name)
                j.damping[0] = damping  # MuJoCo 4: damping is a polynomial, [0] the linear term
        is_hand = "hand" in tree.links[link_name].name or any(f in link_name for f in FINGERS)
        rgba = hand_rgba if is_hand else arm_rgba
        collision_set = set(link.collisions)
        for shape in link.collisions:
            _add_shape(body, spec, shape, collide=True, rgba=rgba)
        for shape in link.visuals:
            # MuJoCo decodes STL/OBJ/MSH only; the UR5's COLLADA visuals fall back to its STL collision
            # meshes, which are drawn anyway.
            unsupported = shape.kind == "mesh" and not str(shape.mesh_file).lower().endswith(_MESH_EXTS)
            if shape not in collision_set and not unsupported:
                _add_shape(body, spec, shape, collide=False, rgba=rgba)
        for child in tree.child_joints(link_name):
            T = child.T_parent_child
            add_link(body, child.child, T[:3, 3], matrix_to_quat(T[:3, :3]), child)

    add_link(parent, tree.root, T_parent_root[:3, 3], matrix_to_quat(T_parent_root[:3, :3]), None)


def _add_actuators(spec: mujoco.MjSpec, trees: dict[str, KinematicTree]) -> None:
    joints = {j.name: j for t in trees.values() for j in t.joints}
    for name in JOINT_NAMES:  # actuator order == the 56-vector order
        j = joints[name]
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        short = name.split("_", 1)[1]
        if short in ARM_JOINTS:
            act.set_to_position(kp=UR5_KP[ARM_JOINTS.index(short)], dampratio=UR5_DAMPRATIO)
        else:
            act.set_to_position(kp=joint_dynamics(name)[3], dampratio=0.9)
        act.ctrlrange = [j.lower, j.upper]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        if j.effort > 0:
            act.forcerange = [-j.effort, j.effort]
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE


def build_rig_spec(desc: RigDescription | None = None, options: SceneOptions | None = None) -> mujoco.MjSpec:
    """The rig without task objects; a task adds its objects with ``task.build(spec)``."""
    desc = desc or RigDescription()
    options = options or SceneOptions()
    spec = mujoco.MjSpec()
    spec.modelname = "lima_bimanual_rig"
    spec.compiler.degree = False  # every angle here is in radians (MJCF defaults to degrees)
    spec.option.timestep = options.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0  # stiffer friction: objects held in a grasp slip less
    spec.visual.global_.offwidth, spec.visual.global_.offheight = options.offscreen_size
    spec.visual.quality.shadowsize = 4096 if options.shadows else 0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.stat.center, spec.stat.extent = [0.35, 0.0, 0.2], 1.2

    world = spec.worldbody
    floor_h = desc.table_size[2]
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], pos=[0, 0, -floor_h],
        rgba=[0.45, 0.47, 0.5, 1], contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY,
    )  # fmt: skip
    sx, sy, _ = desc.table_size
    world.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx / 2, sy / 2, 0.02],
        pos=[desc.table_center_x, 0, -0.02], rgba=[0.72, 0.6, 0.45, 1],
        contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY, friction=[0.9, 0.01, 0.001],
    )  # fmt: skip
    # Room walls: cameras that look past the table see a wall, not the empty background.
    for i, (pos, size) in enumerate(
        [((1.9, 0, 0.5), (0.02, 2.2, 1.6)), ((-1.3, 0, 0.5), (0.02, 2.2, 1.6)),
         ((0.3, 2.2, 0.5), (1.6, 0.02, 1.6)), ((0.3, -2.2, 0.5), (1.6, 0.02, 1.6))]
    ):  # fmt: skip
        world.add_geom(
            name=f"wall{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(size), pos=list(pos),
            rgba=[0.82, 0.83, 0.85, 1], contype=0, conaffinity=0,
        )  # fmt: skip
    for i, (x, y) in enumerate([(0.35, 0.8), (0.9, -0.8)]):
        light = world.add_light(name=f"light{i}", pos=[x, y, 1.6], dir=[0, -0.3 * np.sign(y), -1])
        light.castshadow = options.shadows
        light.diffuse = [0.45, 0.45, 0.45]

    trees = {side: desc.arm_hand_tree(side) for side in SIDES}
    for side in SIDES:
        add_tree(spec, world, trees[side], desc.T_base_armbase(side))
        flange = spec.body(root_link(side))
        flange.add_site(name=wrist_site(side), size=[0.008, 0, 0], rgba=[1, 0.2, 0.2, 0.6], group=4)
        for finger in FINGERS:
            tip = spec.body(f"{side}_{finger}_fingertip")
            tip.add_site(
                name=fingertip_site(side, finger), size=[0.004, 0, 0], rgba=[0.2, 1, 0.2, 0.8], group=4
            )
    _add_actuators(spec, trees)

    for cam in desc.cameras:
        body = world if cam.body == "world" else spec.body(cam.body)
        if body is None:
            raise ConfigError(f"camera {cam.name!r} is fixed to unknown body {cam.body!r}")
        body.add_camera(name=cam.name, pos=list(cam.pos), quat=list(cam.quat()), fovy=cam.fovy_deg)
    return spec
