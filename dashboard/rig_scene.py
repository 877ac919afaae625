"""The rig in the browser: MuJoCo's bodies and geoms sent to viser once, then only body poses.

The geometry comes from the same rig description the simulation compiles (``robots.mjcf_scene`` plus
the task's objects): the UR5 meshes, the SharpaWave hand's shapes, the table and the objects. A private
``MjData`` poses the bodies from a 56-vector (``mj_kinematics``), so the live rig, an episode being
scrubbed and a policy rollout are all drawn the same way, and the dashboard never touches the data of a
simulation that another thread steps.
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh
import viser

from robots.layout import DIM, JOINT_NAMES, as_vector
from robots.mjcf_scene import SceneOptions, build_rig_spec
from robots.rig_description import RigDescription, home_configuration
from robots.tasks import make_task

ROOT = "/rig"
_SKIP_WORLD = ("floor", "wall")  # the room would hide the rig from the browser's orbit camera


class RigKinematics:
    """Body poses of the rig (and the task's objects) for a given 56-vector."""

    def __init__(self, description: RigDescription | None = None, task: str | None = "stack_cup"):
        spec = build_rig_spec(description or RigDescription(), SceneOptions())
        if task:
            make_task(task).build(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in JOINT_NAMES])
        self._free = {
            m.body(m.jnt_bodyid[j]).name: int(m.jnt_qposadr[j])
            for j in np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
        }
        self.home_objects = {b: self.data.qpos[a : a + 7].copy() for b, a in self._free.items()}
        self.pose(home_configuration())

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(self._free)

    def pose(self, q: np.ndarray, objects: dict[str, np.ndarray] | None = None) -> None:
        """Set the joints (and any object poses given) and run forward kinematics."""
        self.data.qpos[self._qadr] = as_vector(q, "joint positions")
        for name, pose in (objects or {}).items():
            if name in self._free:
                a = self._free[name]
                self.data.qpos[a : a + 7] = pose
        mujoco.mj_kinematics(self.model, self.data)

    def body_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(position, wxyz) of a body after the last ``pose``."""
        b = self.model.body(name).id
        return self.data.xpos[b].copy(), self.data.xquat[b].copy()


def _geom_mesh(m: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    """A geom as a triangle mesh in its own frame (None for planes and types not drawn)."""
    t, size = int(m.geom_type[g]), m.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size)
    if t == G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if t == G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=(12, 12))
    if t == G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    if t == G.mjGEOM_ELLIPSOID:
        s = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        s.apply_scale(size)
        return s
    if t == G.mjGEOM_MESH:
        mid = m.geom_dataid[g]
        v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
        return trimesh.Trimesh(
            m.mesh_vert[v0 : v0 + nv].copy(), m.mesh_face[f0 : f0 + nf].copy(), process=False
        )
    return None


def _rgb(m: mujoco.MjModel, g: int) -> tuple[int, int, int]:
    rgba = m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g]
    return tuple(round(255 * float(c)) for c in rgba[:3])  # type: ignore[return-value]


def body_meshes(m: mujoco.MjModel) -> dict[int, list[tuple[tuple[int, int, int], trimesh.Trimesh]]]:
    """Per body, its geoms merged by colour, in the body frame. World geoms: only the table."""
    per_body: dict[int, dict[tuple[int, int, int], list[trimesh.Trimesh]]] = {}
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b == 0 and m.geom(g).name.startswith(_SKIP_WORLD):
            continue
        mesh = _geom_mesh(m, g)
        if mesh is None:
            continue
        T = np.eye(4)
        T[:3, :3] = trimesh.transformations.quaternion_matrix(m.geom_quat[g])[:3, :3]
        T[:3, 3] = m.geom_pos[g]
        mesh.apply_transform(T)
        per_body.setdefault(b, {}).setdefault(_rgb(m, g), []).append(mesh)
    return {
        b: [(c, trimesh.util.concatenate(ms)) for c, ms in groups.items()] for b, groups in per_body.items()
    }


class RigSceneView:
    """The rig's nodes in a viser scene, nested like MuJoCo's body tree.

    Each node holds its pose relative to its parent body, so ``show`` sends only what a joint changed:
    one rotation per moving revolute joint (its child's translation stays fixed), where world poses
    would resend every descendant of a moving arm. Every update costs the dashboard's thread and makes
    each browser tab re-render.
    """

    def __init__(self, server: viser.ViserServer, kinematics: RigKinematics, root: str = ROOT):
        self.server, self.kin, self.root = server, kinematics, root
        m = kinematics.model
        meshes = body_meshes(m)
        self.frames: dict[str, viser.FrameHandle] = {}
        path = {0: root}
        for b in range(m.nbody):  # parents come before children in MuJoCo's body order
            name = m.body(b).name or ("world" if b == 0 else f"body{b}")
            if b:
                path[b] = f"{path[int(m.body_parentid[b])]}/{name}"
            self.frames[name] = server.scene.add_frame(path[b], show_axes=False)
            for i, (color, mesh) in enumerate(meshes.get(b, [])):
                server.scene.add_mesh_simple(
                    f"{path[b]}/geom{i}",
                    mesh.vertices.astype(np.float32),
                    mesh.faces.astype(np.uint32),
                    color=color,
                    flat_shading=False,
                )
        self._ids = list(range(1, m.nbody))  # the world node stays at the identity
        self._parents = np.array([int(m.body_parentid[b]) for b in self._ids])
        self._handles = [self.frames[m.body(b).name or f"body{b}"] for b in self._ids]
        self._sent = np.full((len(self._ids), 7), np.nan)
        self.updates = 0  # node properties sent (changed ones only)
        self.last_q = np.full(DIM, np.nan)
        self._objects_shown = True

    def objects_visible(self, visible: bool) -> None:
        """Show or hide the task's objects (episodes do not record where they were)."""
        if visible != self._objects_shown:
            for name in self.kin.object_names:
                if name in self.frames:
                    self.frames[name].visible = visible
            self._objects_shown = visible

    def local_poses(self) -> np.ndarray:
        """(bodies, 7): each body's position and wxyz relative to its parent, after the last pose."""
        d, par, ids = self.kin.data, self._parents, self._ids
        R_par = d.xmat[par].reshape(-1, 3, 3)
        p = np.einsum("nji,nj->ni", R_par, d.xpos[ids] - d.xpos[par])  # R_parent^T (x - x_parent)
        a, b = d.xquat[par], d.xquat[ids]  # conj(q_parent) * q_body
        w1, v1 = a[:, :1], -a[:, 1:]
        w2, v2 = b[:, :1], b[:, 1:]
        quat = np.concatenate(
            [w1 * w2 - np.sum(v1 * v2, axis=1, keepdims=True), w1 * v2 + w2 * v1 + np.cross(v1, v2)], axis=1
        )
        return np.concatenate([p, quat], axis=1)

    def show(self, q: np.ndarray, objects: dict[str, np.ndarray] | None = None) -> int:
        """Pose the rig from ``q`` (and object poses); returns how many node properties were sent."""
        self.kin.pose(q, objects)
        self.last_q = np.asarray(q, dtype=float).copy()
        now = self.local_poses()
        changed = ~(np.abs(now - self._sent) < 1e-5)
        pos_moved = np.flatnonzero(changed[:, :3].any(axis=1))
        rot_moved = np.flatnonzero(changed[:, 3:].any(axis=1))
        sent = int(pos_moved.size + rot_moved.size)
        if sent:
            with self.server.atomic():
                for i in pos_moved:
                    self._handles[i].position = now[i, :3]
                for i in rot_moved:
                    self._handles[i].wxyz = now[i, 3:]
            self._sent[pos_moved, :3] = now[pos_moved, :3]
            self._sent[rot_moved, 3:] = now[rot_moved, 3:]
            self.updates += sent
        return sent
