"""``SimRig``: the whole rig in MuJoCo, behind the hardware-neutral :class:`~robots.rig.Rig` interface.

Physics runs at a fixed step that divides the control period exactly (``fps`` 30 and at most 2 ms:
17 steps of 1.96 ms); within a period the position targets ramp linearly from the previous command to
the new one, as a servo interpolator on the real arms would.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from robots.errors import ClosedError, CommandError, ConfigError, DescriptionError
from robots.layout import JOINT_NAMES, as_vector, joint_limits
from robots.mjcf_scene import SceneOptions, build_rig_spec, fingertip_site, wrist_site
from robots.offscreen import CameraRenderer
from robots.render_pool import RenderPool
from robots.rig import CommandFilter, CommandReport, Observation, Rig, TaskOutcome
from robots.rig_description import RigDescription, home_configuration
from robots.rotations import matrix_to_quat
from robots.sharpa_wave import FINGERS, SIDES
from robots.tasks import ProgressTracker, Task, TaskStatus, make_task


@dataclass(frozen=True)
class SimRigConfig:
    """How the simulated rig runs."""

    fps: float = 30.0  # control (and camera) rate, Hz
    max_physics_dt: float = 0.002  # upper bound on the physics step, s
    image_size: tuple[int, int] = (224, 224)  # camera image height, width in pixels
    cameras: tuple[str, ...] | None = None  # cameras to render; None = all three
    render: bool = True  # render camera images in observe()
    shadows: bool = False  # many times slower in software rendering (benchmarks/results/sim_rig.md)
    # camera rendering in this many worker processes (robots/render_pool.py), beside the physics;
    # 0: in the calling thread. Same images byte for byte either way.
    render_workers: int = 0
    task: str | None = "stack_cup"  # registered task whose objects are added; None = empty table
    velocity_scale: float = 1.0  # per-step rate limit as a fraction of the rated joint velocities
    description: RigDescription = field(default_factory=RigDescription)  # rig geometry and hand model

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"fps must be a positive number, got {self.fps}")
        if not 0 < self.max_physics_dt <= 0.01:
            raise ConfigError(f"max_physics_dt must be in (0, 0.01] s, got {self.max_physics_dt}")
        if not (isinstance(self.render_workers, int) and 0 <= self.render_workers <= 8):
            raise ConfigError(f"render_workers must be an int in [0, 8], got {self.render_workers!r}")
        h, w = self.image_size
        if not (isinstance(h, int) and isinstance(w, int) and 16 <= h <= 2160 and 16 <= w <= 3840):
            raise ConfigError(
                f"image_size must be (height, width) ints in [16, 2160] x [16, 3840], got {self.image_size}"
            )


class SimRig(Rig):
    """The bimanual rig simulated in MuJoCo."""

    def __init__(self, config: SimRigConfig | None = None, **overrides):
        config = config or SimRigConfig()
        if overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        self.description = config.description
        self.fps = config.fps
        self.n_substeps = max(1, math.ceil(round(1.0 / (config.fps * config.max_physics_dt), 9)))
        self.physics_dt = 1.0 / (config.fps * self.n_substeps)
        h, w = config.image_size
        spec = build_rig_spec(
            config.description,
            SceneOptions(
                timestep=self.physics_dt, shadows=config.shadows, offscreen_size=(max(w, 640), max(h, 480))
            ),
        )
        self.task: Task | None = make_task(config.task) if config.task else None
        if self.task is not None:
            self.task.build(spec)
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        if self.task is not None:
            self.task.bind(self.model)
        self.tracker = ProgressTracker(self.task.stages if self.task else ())

        actuators = [self.model.actuator(i).name for i in range(self.model.nu)]
        if actuators != list(JOINT_NAMES):
            raise DescriptionError(f"actuator order {actuators[:3]}... does not match the 56-vector layout")
        jids = [self.model.joint(n).id for n in JOINT_NAMES]
        self._qadr = np.array([self.model.jnt_qposadr[j] for j in jids])
        self._vadr = np.array([self.model.jnt_dofadr[j] for j in jids])
        self._wrist_sites = {s: self.model.site(wrist_site(s)).id for s in SIDES}
        self._tip_sites = {s: [self.model.site(fingertip_site(s, f)).id for f in FINGERS] for s in SIDES}

        all_cams = tuple(c.name for c in config.description.cameras)
        self.camera_names = config.cameras if config.cameras is not None else all_cams
        unknown = set(self.camera_names) - set(all_cams)
        if unknown:
            raise ConfigError(f"unknown cameras {sorted(unknown)}; the rig has {list(all_cams)}")
        self._renderer: CameraRenderer | None = None
        self._render_pool: RenderPool | None = None

        self.limits = joint_limits()
        self.filter = CommandFilter(self.limits, self.period, config.velocity_scale)
        self._target = home_configuration()
        self._prev_target = self._target.copy()
        self._closed = False
        self.reset(seed=0)

    # --- Rig interface -------------------------------------------------------------------------
    def describe(self) -> dict:
        return {
            "kind": "sim",
            "image_size": list(self.config.image_size),
            "physics_dt": self.physics_dt,
            "hand_model": str(self.config.description.hand_model_dir or "generated"),
            "description": repr(dataclasses.replace(self.config.description, cameras=())),
        }

    @property
    def task_name(self) -> str | None:
        return self.task.name if self.task is not None else None

    @property
    def task_instruction(self) -> str:
        return self.task.instruction if self.task is not None else ""

    def task_outcome(self) -> TaskOutcome:
        return TaskOutcome(bool(self.tracker.success), dict(self.tracker.reached))

    def reset(self, seed: int | None = None) -> Observation:
        mujoco.mj_resetData(self.model, self.data)
        home = home_configuration()
        self.data.qpos[self._qadr] = home
        self.data.ctrl[:] = home
        self._target, self._prev_target = home.copy(), home.copy()
        if self.task is not None:
            self.task.reset(self.model, self.data, np.random.default_rng(seed))
        mujoco.mj_forward(self.model, self.data)
        self.tracker.reset()
        return self.observe()

    def command(self, targets: np.ndarray) -> CommandReport:
        self._check_open()
        # relative to the target at the last step: however many commands come within one period
        # (sample-driven retargeting), together they move at most one period's worth
        report = self.filter.apply(targets, self._prev_target)
        self._target = report.target
        return report

    def step(self) -> None:
        self._check_open()
        start, end = self._prev_target, self._target
        for i in range(1, self.n_substeps + 1):
            self.data.ctrl[:] = start + (end - start) * (i / self.n_substeps)
            mujoco.mj_step(self.model, self.data)
        self._prev_target = end.copy()
        if self.task is not None:
            self.tracker.update(self.task.evaluate(self.model, self.data))

    def observe(self, images: bool | None = None) -> Observation:
        """The current state; camera images when ``images`` (default: the config's ``render``)."""
        self._check_open()
        t_ns = time.monotonic_ns()
        d = self.data
        poses, tips = {}, {}
        for side in SIDES:
            sid = self._wrist_sites[side]
            p_w, R_w = d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()
            poses[side] = np.concatenate([p_w, matrix_to_quat(R_w)])
            tips[side] = (d.site_xpos[self._tip_sites[side]] - p_w) @ R_w  # R_w^T (p - p_w), row-wise
        want_images = self.config.render if images is None else images
        images, image_t = {}, {}
        if want_images and self.config.render_workers and self.camera_names:
            images = self._pool().submit(d)  # rendered beside the next physics step, read when needed
            image_t = dict.fromkeys(self.camera_names, t_ns)
        elif want_images:
            for cam in self.camera_names:
                images[cam] = self.render(cam)
                image_t[cam] = time.monotonic_ns()
        return Observation(
            t_ns=t_ns,
            q=d.qpos[self._qadr].copy(),
            qd=d.qvel[self._vadr].copy(),
            images=images,
            image_t_ns=image_t,
            pose_base_wrist=poses,
            p_wrist_fingertips=tips,
            sim_time=float(d.time),
            target=self._target.copy(),
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._render_pool is not None:
            self._render_pool.close()
            self._render_pool = None
        self._closed = True

    # --- simulation extras ---------------------------------------------------------------------
    def render(self, camera: str) -> np.ndarray:
        """One camera image, (H, W, 3) uint8."""
        if self._renderer is None:
            h, w = self.config.image_size
            self._renderer = CameraRenderer(self.model, h, w, shadows=self.config.shadows)
        return self._renderer.render(self.data, camera)

    def _pool(self) -> RenderPool:
        if self._render_pool is None:
            h, w = self.config.image_size
            workers, shadows = self.config.render_workers, self.config.shadows
            self._render_pool = RenderPool(self.model, self.camera_names, h, w, workers, shadows=shadows)
        return self._render_pool

    def task_status(self) -> TaskStatus:
        """The task's instantaneous stages and success (latched progress: ``self.tracker``)."""
        if self.task is None:
            return TaskStatus({}, False)
        return self.task.evaluate(self.model, self.data)

    def task_measures(self) -> dict[str, float]:
        """The task's continuous measures of this state (:meth:`Task.measures`); none without a task."""
        return {} if self.task is None else self.task.measures(self.model, self.data)

    def object_poses(self) -> dict[str, np.ndarray]:
        """The free bodies' poses (the task's objects), xyz + wxyz in the world frame."""
        m, out = self.model, {}
        for j in np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE):
            adr = m.jnt_qposadr[j]
            out[m.body(m.jnt_bodyid[j]).name] = self.data.qpos[adr : adr + 7].copy()
        return out

    def set_joint_positions(self, q: np.ndarray) -> None:
        """Teleport the robot to ``q`` (within limits) and hold it there: for tests and scripted resets."""
        q = as_vector(q, "joint positions")
        if not self.limits.contains(q, tol=1e-3):  # measured states may sit a hair past a limit
            raise CommandError("joint positions outside the joint limits; clamp them first")
        q = self.limits.clip(q)
        self.data.qpos[self._qadr] = q
        self.data.qvel[self._vadr] = 0.0
        self.data.ctrl[:] = q
        self._target, self._prev_target = q.copy(), q.copy()
        mujoco.mj_forward(self.model, self.data)

    @property
    def target(self) -> np.ndarray:
        return self._target.copy()

    @property
    def joint_qpos_address(self) -> np.ndarray:
        """MuJoCo ``qpos`` indices of the 56-vector's joints, in layout order (for writing a logged
        state back into ``data`` to score it, as ``benchmarks/rescore_trials.py`` does)."""
        return self._qadr.copy()

    def measured_joints(self) -> np.ndarray:
        """(56,) joint positions now: an observation's ``q``, without rendering or the rest of it."""
        return self.data.qpos[self._qadr].copy()

    def _check_open(self) -> None:
        if self._closed:
            raise ClosedError("SimRig is closed")

    def __del__(self) -> None:  # renderers hold GL contexts: release them even if close() was forgotten
        try:
            self.close()
        except Exception:
            pass
