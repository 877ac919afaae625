"""Offscreen camera rendering that works headless no matter when ``mujoco`` was first imported.

``mujoco.Renderer`` binds its OpenGL backend from ``MUJOCO_GL`` at *import* time, so a process that
imported mujoco before setting it gets GLFW and fails without a display. This renderer picks its
context itself: ``MUJOCO_GL`` when set, else EGL when there is no ``DISPLAY``, else GLFW.
Multisampling is off by default: on a software rasterizer (Mesa llvmpipe) it costs more than it shows
at 224 px.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from robots.errors import ClosedError, ConfigError, RenderError


def _gl_context_class():
    backend = os.environ.get("MUJOCO_GL", "").lower().strip() or (
        "glfw" if os.environ.get("DISPLAY") else "egl"
    )
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        elif backend in ("glfw", "glx", "on", "1", "true", "enable", "enabled"):
            from mujoco.glfw import GLContext
        else:
            raise RenderError(f"MUJOCO_GL={backend!r} is not a rendering backend this renderer supports")
    except ImportError as exc:
        raise RenderError(
            f"cannot load the {backend!r} OpenGL backend ({exc}); headless machines need EGL: "
            "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 (scripts/setup_env.sh does this)"
        ) from exc
    return GLContext


class CameraRenderer:
    """Renders a model's named cameras to (H, W, 3) uint8 arrays."""

    def __init__(
        self, model: mujoco.MjModel, height: int, width: int, *, shadows: bool = False, samples: int = 0
    ):
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ConfigError(
                f"image {width}x{height} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}"
            )
        self.model, self.height, self.width = model, height, width
        model.vis.quality.offsamples = samples
        self._gl = _gl_context_class()(width, height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=4000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self.option = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._viewport = mujoco.MjrRect(0, 0, width, height)
        self._pert = mujoco.MjvPerturb()

    def render(self, data: mujoco.MjData, camera: str | int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of ``camera``."""
        self._draw(data, camera)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._viewport, self._ctx)
        return rgb[::-1].copy()  # OpenGL rows run bottom-up

    def render_geom_ids(self, data: mujoco.MjData, camera: str | int) -> np.ndarray:
        """(H, W) int32: the model geom seen at each pixel of ``camera``, -1 where none is (background,
        or decoration that is not a model geom). For checking what a camera sees."""
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            self._draw(data, camera)
            rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(rgb, None, self._viewport, self._ctx)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False
        code = rgb[::-1].astype(np.int64) @ np.array([1, 1 << 8, 1 << 16])  # segid + 1, 0 = background
        table = np.full(self._scene.ngeom + 1, -1, dtype=np.int32)  # segid + 1 -> model geom id
        for g in self._scene.geoms[: self._scene.ngeom]:
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                table[g.segid + 1] = g.objid
        inside = (code > 0) & (code <= self._scene.ngeom)
        return np.where(inside, table[np.clip(code, 0, self._scene.ngeom)], -1).astype(np.int32)

    def _draw(self, data: mujoco.MjData, camera: str | int) -> None:
        if self._ctx is None:
            raise ClosedError("renderer is closed")
        cam_id = (
            camera
            if isinstance(camera, int)
            else mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        )
        if cam_id < 0:
            raise ConfigError(f"unknown camera {camera!r}")
        self._cam.fixedcamid = cam_id
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model, data, self.option, self._pert, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._viewport, self._scene, self._ctx)

    def close(self) -> None:
        if self._ctx is not None:
            self._gl.make_current()
            self._ctx.free()
            self._ctx = None
            self._gl.free()
            self._gl = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
