"""Camera rendering in worker processes, so the simulator's physics and its cameras use both cores.

MuJoCo's Python bindings hold the GIL while they render (measured: a Python thread spinning beside a
render slows it 4x), so render threads cannot overlap; processes can. Each worker owns a GL context
and a copy of the compiled model; the rig hands it the arrays the scene is drawn from (the bodies',
geoms', sites', cameras' and lights' poses of the last forward pass, as they are) through shared
memory, and the worker renders into shared memory. The same compiled model, the same numbers and the
same renderer settings give the same pixels, byte for byte (``tests/test_render_pool.py`` checks it
against rendering in the caller).

:meth:`RenderPool.submit` returns at once with a :class:`FrameImages`, a mapping that waits for its
images the first time one is read. A caller that hands the images on (the recorder's JPEG encoder)
lets the next physics step run while they render; one that reads them at once (a policy) still gets
its cameras rendered side by side. Cameras are dealt to the workers afresh each frame (camera ``i`` of
frame ``k`` goes to worker ``(i + k) % workers``), so three cameras on two workers balance over two
frames instead of one worker always rendering two.

The workers render the model as it was compiled when the pool started: a change to the model's
visual fields afterwards (a recoloured geom) reaches only the caller's own renderer.
"""

from __future__ import annotations

import mmap
import os
import pickle
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator, Mapping
from multiprocessing import shared_memory
from multiprocessing.connection import Connection

import mujoco
import numpy as np

from robots.errors import ClosedError, ConfigError, RenderError

__all__ = ["FrameImages", "RenderPool"]

_REPLY_TIMEOUT_S = 30.0  # a frame that takes this long means a stuck or dead worker


# What the scene is drawn from: the poses a forward pass computed, copied as they are. Recomputing them
# from qpos would not do: after mj_step, qpos is integrated past the poses the caller's renderer draws.
_DRAWN_FROM = (
    "qpos", "mocap_pos", "mocap_quat", "xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis",
    "geom_xpos", "geom_xmat", "site_xpos", "site_xmat", "cam_xpos", "cam_xmat", "light_xpos", "light_xdir",
    "subtree_com",
)  # fmt: skip


def _layout(data: mujoco.MjData) -> list[tuple[str, int, int]]:
    """(field, start, stop) of each drawn-from array in the flat state vector."""
    out, at = [], 0
    for name in _DRAWN_FROM:
        n = getattr(data, name).size
        out.append((name, at, at + n))
        at += n
    return out


def _state_size(model: mujoco.MjModel) -> int:
    return _layout(mujoco.MjData(model))[-1][2]


def _attach(name: str, size: int) -> mmap.mmap:
    """A shared-memory block made by the rig's process, mapped here without registering it with this
    process's resource tracker (which would unlink it when this process exits)."""
    fd = os.open(f"/dev/shm/{name}", os.O_RDWR)
    try:
        return mmap.mmap(fd, size)
    finally:
        os.close(fd)


def _serve(conn: Connection) -> None:
    """A render process: for each (frame, slot, camera indices) it is sent, render those cameras of that
    slot's state into that slot's images, and answer the frame."""
    from robots.offscreen import CameraRenderer

    # Ctrl-C at a terminal reaches the whole process group: the rig's process decides, and closes us
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    setup = conn.recv()
    model_map = _attach(setup["model"], setup["model_bytes"])
    model = pickle.loads(model_map[: setup["model_bytes"]])
    model_map.close()
    data = mujoco.MjData(model)
    slots, h, w, cameras = setup["slots"], setup["height"], setup["width"], tuple(setup["cameras"])
    layout = _layout(data)
    state_map = _attach(setup["state"], 8 * slots * layout[-1][2])
    image_map = _attach(setup["images"], slots * len(cameras) * h * w * 3)
    states = np.ndarray((slots, layout[-1][2]), np.float64, state_map)
    images = np.ndarray((slots, len(cameras), h, w, 3), np.uint8, image_map)
    renderer = CameraRenderer(model, h, w, shadows=setup["shadows"])
    conn.send("ready")
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the rig's process is gone (closed, or reset by its death)
            break
        if msg is None:
            break
        frame, slot, cams = msg
        s = states[slot]
        for name, a, b in layout:
            getattr(data, name).flat[:] = s[a:b]
        for i in cams:
            images[slot, i] = renderer.render(data, cameras[i])
        try:
            conn.send(frame)
        except OSError:  # the rig's process is gone
            break
    renderer.close()


class FrameImages(Mapping):
    """One frame's camera images, (H, W, 3) uint8 each; reading any waits until all are rendered."""

    def __init__(self, pool: RenderPool, slot: int, frame: int, workers: list[int]):
        self._pool, self._slot, self.frame, self._workers = pool, slot, frame, workers
        self._images: dict[str, np.ndarray] | None = None
        self._lock = threading.Lock()

    def resolve(self) -> dict[str, np.ndarray]:
        """The images (waiting for the workers the first time): a plain dict of arrays the caller owns."""
        with self._lock:
            if self._images is None:
                self._images = self._pool.collect(self._slot, self.frame, self._workers)
            return self._images

    @property
    def ready(self) -> bool:
        return self._images is not None

    def __getitem__(self, camera: str) -> np.ndarray:
        return self.resolve()[camera]

    def __iter__(self) -> Iterator[str]:
        return iter(self._pool.cameras)

    def __len__(self) -> int:
        return len(self._pool.cameras)

    def __contains__(self, camera: object) -> bool:
        return camera in self._pool.cameras


class RenderPool:
    """``workers`` render processes for a model's ``cameras``, ``slots`` frames in flight at most."""

    def __init__(
        self,
        model: mujoco.MjModel,
        cameras: tuple[str, ...],
        height: int,
        width: int,
        workers: int = 2,
        slots: int = 2,
        shadows: bool = False,
    ):
        if workers < 1 or slots < 1:
            raise ConfigError(f"render pool: workers and slots must be >= 1, got {workers}, {slots}")
        if not cameras:
            raise ConfigError("render pool: no cameras to render")
        for cam in cameras:
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, cam) < 0:
                raise ConfigError(f"render pool: unknown camera {cam!r}")
        self.model, self.cameras = model, tuple(cameras)
        self.height, self.width, self.slots = height, width, slots
        self._layout = _layout(mujoco.MjData(model))
        self._state_shm = shared_memory.SharedMemory(create=True, size=8 * slots * _state_size(model))
        image_bytes = slots * len(cameras) * height * width * 3
        self._image_shm = shared_memory.SharedMemory(create=True, size=image_bytes)
        self._states = np.ndarray((slots, _state_size(model)), np.float64, self._state_shm.buf)
        self._images = np.ndarray((slots, len(cameras), height, width, 3), np.uint8, self._image_shm.buf)
        self._pending: list[FrameImages | None] = [None] * slots  # the frame each slot holds
        self._frame = 0
        self._lock = threading.Lock()  # submit may run on one thread while others collect
        # each worker answers its frames in order: the last frame it answered, read under its own lock,
        # so waiting for one worker never blocks a submit or a wait on another
        self._answered = [-1] * workers
        self._reply_locks = [threading.Lock() for _ in range(workers)]
        model_bytes = pickle.dumps(model)
        self._model_shm = shared_memory.SharedMemory(create=True, size=len(model_bytes))
        self._model_shm.buf[: len(model_bytes)] = model_bytes
        setup = {
            "model": self._model_shm.name, "model_bytes": len(model_bytes), "state": self._state_shm.name,
            "images": self._image_shm.name, "slots": slots, "height": height, "width": width,
            "cameras": list(self.cameras), "shadows": bool(shadows),
        }  # fmt: skip
        self._procs: list[subprocess.Popen] = []
        self._conns: list[Connection] | None = []
        try:
            for _ in range(workers):
                self._start_worker(setup)
            for i in range(workers):
                self._reply(i, "ready")
        except BaseException:
            self.close()
            raise
        finally:
            self._free(self._model_shm)  # every worker has its copy of the model (or failed)
            self._model_shm = None

    def _start_worker(self, setup: dict) -> None:
        """A fresh interpreter running this module (not a fork: a forked GL context is unusable; not
        multiprocessing's spawn, which re-runs the caller's main script in the child)."""
        mine, theirs = socket.socketpair()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "robots.render_pool", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),), env=env, stdin=subprocess.DEVNULL,
            )  # fmt: skip
        finally:
            theirs.close()
        conn = Connection(mine.detach())
        self._procs.append(proc)
        self._conns.append(conn)
        conn.send(setup)  # small: it fits the socket's buffer, so a child that died cannot block this

    def submit(self, data: mujoco.MjData) -> FrameImages:
        """Start rendering every camera of ``data``'s current state; returns without waiting."""
        with self._lock:
            self._check_open()
            frame, slot = self._frame, self._frame % self.slots
            previous = self._pending[slot]
        if previous is not None:
            previous.resolve()  # its images leave shared memory before the slot is written again
        with self._lock:
            self._check_open()
            self._frame += 1
            s = self._states[slot]
            for name, a, b in self._layout:
                s[a:b] = getattr(data, name).ravel()
            jobs: dict[int, list[int]] = {}
            for i in range(len(self.cameras)):
                jobs.setdefault((i + frame) % len(self._conns), []).append(i)
            for w, cams in jobs.items():
                try:
                    self._conns[w].send((frame, slot, cams))
                except OSError as exc:  # its end of the pipe is gone
                    code = self._procs[w].poll()
                    raise RenderError(f"render worker {w} died (exit code {code}): {exc}") from exc
            images = FrameImages(self, slot, frame, sorted(jobs))
            self._pending[slot] = images
        return images

    def render(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """Every camera of ``data``'s state, waiting for them."""
        return self.submit(data).resolve()

    def collect(self, slot: int, frame: int, workers: list[int]) -> dict[str, np.ndarray]:
        """Frame ``frame``'s images out of ``slot`` once ``workers`` have answered it (what
        :meth:`FrameImages.resolve` calls)."""
        for w in workers:
            self._wait(w, frame)
        with self._lock:
            self._check_open()
            out = {c: self._images[slot, i].copy() for i, c in enumerate(self.cameras)}
            pending = self._pending[slot]
            if pending is not None and pending.frame == frame:
                self._pending[slot] = None
        return out

    def _wait(self, w: int, frame: int) -> None:
        with self._reply_locks[w]:
            while self._answered[w] < frame:
                self._answered[w] = self._reply(w)

    def _reply(self, w: int, expected: object = None):
        conns = self._conns
        if conns is None:
            raise ClosedError("render pool is closed")
        conn, proc = conns[w], self._procs[w]
        waited = 0.0
        while not conn.poll(1.0):
            waited += 1.0
            if proc.poll() is not None:
                raise RenderError(f"render worker {w} died (exit code {proc.returncode})")
            if waited >= _REPLY_TIMEOUT_S:
                raise RenderError(f"render worker {w} sent nothing for {waited:.0f} s")
        try:
            got = conn.recv()
        except EOFError as exc:
            raise RenderError(f"render worker {w} closed its pipe (exit code {proc.poll()})") from exc
        if expected is not None and got != expected:
            raise RenderError(f"render worker {w} answered {got!r}, expected {expected!r}")
        return got

    def _check_open(self) -> None:
        if self._conns is None:
            raise ClosedError("render pool is closed")

    def close(self) -> None:
        conns, self._conns = getattr(self, "_conns", None), None
        for c in conns or ():
            try:
                c.send(None)
            except (OSError, ValueError):
                pass
        for p in getattr(self, "_procs", ()):
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        for c in conns or ():
            c.close()
        self._procs = []
        for name in ("_states", "_images"):
            if hasattr(self, name):
                delattr(self, name)
        for name in ("_model_shm", "_state_shm", "_image_shm"):
            self._free(getattr(self, name, None))
            setattr(self, name, None)

    @staticmethod
    def _free(shm: shared_memory.SharedMemory | None) -> None:
        if shm is not None:
            shm.close()
            try:
                shm.unlink()
            except FileNotFoundError:
                pass

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


if __name__ == "__main__":  # a render worker, started by RenderPool with its end of a socket pair
    _serve(Connection(int(sys.argv[1])))
