"""Writes one episode to HDF5 off the control loop, crash-safe.

The control loop calls :meth:`EpisodeWriter.add_frame` (it never blocks: images are handed to a JPEG
encoder pool and the frame to a bounded queue) and :meth:`add_operator_sample` for raw device samples.
A writer thread appends to the file in HDF5 SWMR mode and flushes every ``flush_interval_s``, so a
crash loses at most that much and the file stays readable. :meth:`finish` drains the queue, writes the
outcome, and renames ``episode_NNNNNN.h5.partial`` to ``episode_NNNNNN.h5`` atomically. An I/O error
(a full disk) stops the writer and is raised as :class:`RecorderError` from the next call; files of
earlier episodes are never touched.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from recorder import schema
from recorder.errors import RecorderError
from recorder.image_codec import encode_jpeg
from robots.errors import ConfigError
from robots.layout import JOINT_NAMES
from robots.rig import Observation


@dataclass(frozen=True)
class RecorderConfig:
    flush_interval_s: float = 1.0  # at most this much is lost in a crash
    jpeg_quality: int = 90  # 1..100
    queue_frames: int = 240  # frames that may wait for the disk before frames are dropped (counted)
    encoder_threads: int = 2  # JPEG encoder pool size
    min_free_bytes: int = 256 * 1024 * 1024  # stop cleanly (RecorderError) before the disk is this full

    def __post_init__(self) -> None:
        if not 0.05 <= self.flush_interval_s <= 60:
            raise ConfigError(f"flush_interval_s must be in [0.05, 60], got {self.flush_interval_s}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality must be in [1, 100], got {self.jpeg_quality}")
        if self.queue_frames < 1 or self.encoder_threads < 1:
            raise ConfigError(
                f"queue_frames and encoder_threads must be >= 1, got {self.queue_frames}, "
                f"{self.encoder_threads}"
            )


@dataclass
class EpisodeMeta:
    task: str
    instruction: str
    fps: float
    camera_names: tuple[str, ...]
    operator: str = "unknown"
    calibration_profile: dict[str, Any] | None = None
    rig: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None  # the simulated task's initial-condition seed (replay needs it)
    object_names: tuple[str, ...] = ()  # task objects whose poses each frame records (simulation only)
    labels_from_frame: int = 0  # first frame whose action is the demonstrator's (after a policy: > 0)
    command_noise: dict[str, Any] | None = None  # DART noise parameters: every frame then carries its noise
    device_clocks: bool = False  # every frame carries the cameras' and controllers' own clocks (hardware)


def episode_paths(directory: Path, index: int) -> tuple[Path, Path]:
    stem = directory / f"episode_{index:06d}"
    return stem.with_name(stem.name + schema.PARTIAL_SUFFIX), stem.with_name(stem.name + schema.FINAL_SUFFIX)


def next_episode_index(directory: Path) -> int:
    """One past the highest index of any finished or partial episode in ``directory``."""
    best = -1
    for p in directory.glob("episode_*.h5*"):
        try:
            best = max(best, int(p.name.split("_")[1].split(".")[0]))
        except (IndexError, ValueError):
            continue
    return best + 1


class EpisodeWriter:
    def __init__(
        self,
        directory: str | Path,
        meta: EpisodeMeta,
        config: RecorderConfig | None = None,
        index: int | None = None,
    ):
        self.config = config or RecorderConfig()
        self.meta = meta
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.index = next_episode_index(self.directory) if index is None else index
        self.partial_path, self.final_path = episode_paths(self.directory, self.index)
        if self.partial_path.exists() or self.final_path.exists():
            raise RecorderError(f"episode {self.index} already exists in {self.directory}")
        self.counts = {"frames": 0, "dropped_frames": 0, "operator_samples": 0}
        self._queue: queue.Queue = queue.Queue(maxsize=self.config.queue_frames)
        self._pool = ThreadPoolExecutor(self.config.encoder_threads, thread_name_prefix="jpeg")
        self._op_lock = threading.Lock()
        self._domains: list[str] | None = None  # each camera's clock domain, from the first frame
        self._op_pending: dict[str, list[tuple[int, np.ndarray, bool]]] = {
            k: [] for k in schema.NATIVE_STREAMS
        }
        self._error: BaseException | None = None
        self._last_size = 0
        self._closed = False
        try:
            self._file = self._create()
        except OSError as exc:
            raise RecorderError(f"cannot create {self.partial_path}: {exc}") from exc
        self._thread = threading.Thread(target=self._run, name=f"episode-writer-{self.index}", daemon=True)
        self._thread.start()

    # --- producer side (the control loop) ------------------------------------------------------
    def add_frame(
        self,
        obs: Observation,
        action: np.ndarray,
        t_ns: int | None = None,
        object_poses: dict[str, np.ndarray] | None = None,
        command_noise: np.ndarray | None = None,
    ) -> None:
        """Queue one synchronized frame. Never blocks; a full queue drops the frame and counts it.

        ``object_poses``: name -> (7,) pose, for each of the meta's ``object_names``.
        ``command_noise``: (56,) noise the command was sent with, when the meta has ``command_noise``.
        """
        self._raise_if_failed()
        if (command_noise is None) != (self.meta.command_noise is None):
            raise RecorderError(
                "command_noise must be given with every frame exactly when the episode's meta declares it"
            )
        missing = [c for c in self.meta.camera_names if c not in obs.images]
        if missing:
            raise RecorderError(f"observation lacks camera images {missing}")
        objects = None
        if self.meta.object_names:
            absent = [n for n in self.meta.object_names if n not in (object_poses or {})]
            if absent:
                raise RecorderError(f"frame lacks the poses of objects {absent}")
            objects = np.stack(
                [np.asarray(object_poses[n], float).reshape(7) for n in self.meta.object_names]
            )  # type: ignore[index]
        jpegs: list[Future] = [
            self._pool.submit(_encode_camera, obs.images, c, self.config.jpeg_quality)
            for c in self.meta.camera_names
        ]
        sides = ("left", "right")
        tick = obs.t_ns if t_ns is None else int(t_ns)
        # images keep their offset from the state read, on the frame's own clock (which may be virtual)
        image_t = [tick + obs.image_t_ns.get(c, obs.t_ns) - obs.t_ns for c in self.meta.camera_names]
        item = {
            "t_ns": tick,
            "state": np.asarray(obs.q, float),
            "action": np.asarray(action, float),
            "velocity": np.asarray(obs.qd, float),
            "pose_base_wrist": np.stack([obs.pose_base_wrist[s] for s in sides]),
            "p_wrist_fingertips": np.stack([obs.p_wrist_fingertips[s] for s in sides]),
            "image_t_ns": np.array(image_t, np.int64),
            "jpegs": jpegs,
        }
        if objects is not None:
            item[schema.OBJECT_POSES] = objects
        if self.meta.device_clocks:
            dev_t = getattr(obs, "image_device_t_ms", {})
            numbers = getattr(obs, "image_frame_number", {})
            ctl = getattr(obs, "arm_controller_t_s", {})
            item[schema.IMAGE_DEVICE_T_MS] = np.array([dev_t.get(c, np.nan) for c in self.meta.camera_names])
            item[schema.IMAGE_FRAME_NUMBER] = np.array(
                [numbers.get(c, -1) for c in self.meta.camera_names], np.int64
            )
            item[schema.ARM_CONTROLLER_T_S] = np.array([ctl.get(s, np.nan) for s in sides])
            if self._domains is None:
                self._domains = [
                    getattr(obs, "image_device_t_domain", {}).get(c, "") for c in self.meta.camera_names
                ]
        if command_noise is not None:
            noise = np.asarray(command_noise, float)
            if noise.shape != (56,) or not np.all(np.isfinite(noise)):
                raise RecorderError(f"command_noise must be 56 finite values, got shape {noise.shape}")
            item[schema.COMMAND_NOISE] = noise
        try:
            self._queue.put_nowait(item)
            self.counts["frames"] += 1
        except queue.Full:
            self.counts["dropped_frames"] += 1

    def add_operator_sample(
        self, stream: str, t_ns: int, value: np.ndarray | float | None, valid: bool
    ) -> None:
        """A raw device sample at its native rate (``stream``: wrist_left, glove_right, clutch, ...)."""
        if stream not in schema.OPERATOR_STREAMS:
            raise RecorderError(
                f"unknown operator stream {stream!r}; expected one of {list(schema.OPERATOR_STREAMS)}"
            )
        self._add_native(f"{schema.OPERATOR}/{stream}", t_ns, value, valid)
        self.counts["operator_samples"] += 1

    def add_servo_state(self, t_ns: int, q: np.ndarray) -> None:
        """Joint state at the rig's servo rate (125 Hz on a UR CB3), beside the per-frame state."""
        self._add_native(f"{schema.RIG}/servo_state", t_ns, q, True)

    def add_arm_servo_sample(self, side: str, t_ns: int, controller_t_s: float, q: np.ndarray) -> None:
        """One servo tick of a UR arm: the controller's clock beside the host's, and the measured joints."""
        if side not in ("left", "right"):
            raise RecorderError(f"arm side must be 'left' or 'right', got {side!r}")
        value = np.concatenate([[float(controller_t_s)], np.asarray(q, float).reshape(6)])
        self._add_native(f"{schema.RIG}/servo_{side}", t_ns, value, True)

    def _add_native(self, path: str, t_ns: int, value, valid: bool) -> None:
        dim = schema.NATIVE_STREAMS[path]
        v = np.full(dim, np.nan) if value is None else np.asarray(value, float).reshape(dim)
        with self._op_lock:
            self._op_pending[path].append((int(t_ns), v, bool(valid)))

    def finish(
        self,
        success: bool | None = None,
        stages: dict[str, bool] | None = None,
        counts: dict | None = None,
        labels_from_frame: int | None = None,
    ) -> Path:
        """Drain, write the outcome, rename into place. Returns the finished file's path.

        ``labels_from_frame``: where the demonstrator's labels start, when that was decided while
        recording (a takeover on a cue); None keeps the value given at the start. One outside the
        recorded frames is refused, and the episode stays unfinished (its frames are kept)."""
        self._stop_thread()
        self._raise_if_failed()
        n = self.counts["frames"]
        if labels_from_frame is not None and not 0 <= labels_from_frame < n:
            self._file.close()  # the frames stay on disk, in the partial file
            raise RecorderError(f"labels_from_frame {labels_from_frame} outside the {n} frames recorded")
        try:
            self._file.close()
            with h5py.File(self.partial_path, "r+") as f:
                f.attrs["status"] = schema.STATUS_COMPLETE
                if self._domains is not None:
                    f.attrs["image_device_t_domain"] = json.dumps(self._domains)
                f.attrs["success"] = bool(success) if success is not None else False
                f.attrs["success_known"] = success is not None
                f.attrs["stages"] = json.dumps(stages or {})
                f.attrs["counts"] = json.dumps({**self.counts, **(counts or {})})
                f.attrs["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S")
                if labels_from_frame is not None:
                    f.attrs[schema.LABELS_FROM_FRAME] = int(labels_from_frame)
            _fsync(self.partial_path)
            os.replace(self.partial_path, self.final_path)
            _fsync_dir(self.directory)
        except OSError as exc:
            raise RecorderError(f"cannot finalize {self.partial_path}: {exc}") from exc
        return self.final_path

    def discard(self) -> None:
        """Throw the episode away (the operator pressed discard)."""
        self._stop_thread()
        try:
            self._file.close()
        except Exception:
            pass
        self.partial_path.unlink(missing_ok=True)

    @property
    def backlog(self) -> int:
        """Frames waiting for the disk (a dashboard warns when this grows)."""
        return self._queue.qsize()

    @property
    def error(self) -> BaseException | None:
        return self._error

    # --- writer thread -------------------------------------------------------------------------
    def _create(self) -> h5py.File:
        f = h5py.File(self.partial_path, "w", libver="latest")
        m = self.meta
        attrs = {
            "schema": schema.SCHEMA,
            "schema_version": schema.SCHEMA_VERSION,
            "status": schema.STATUS_RECORDING,
            "task": m.task,
            "instruction": m.instruction,
            "fps": float(m.fps),
            "camera_names": json.dumps(list(m.camera_names)),
            "joint_names": json.dumps(list(JOINT_NAMES)),
            "operator": m.operator,
            "calibration_profile": json.dumps(m.calibration_profile) if m.calibration_profile else "",
            "rig": json.dumps(m.rig),
            "seed": -1 if m.seed is None else int(m.seed),
            "started_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "image_codec": "jpeg",
            "jpeg_quality": self.config.jpeg_quality,
            "success": False,
            "success_known": False,
            "stages": "{}",
            "counts": "{}",
            schema.LABELS_FROM_FRAME: int(m.labels_from_frame),
        }
        for k, v in attrs.items():
            f.attrs[k] = v
        g = f.create_group(schema.FRAMES)
        shapes = dict(schema.FRAME_DATASETS)
        if m.object_names:
            f.attrs[schema.OBJECT_NAMES] = json.dumps(list(m.object_names))
            shapes = {schema.OBJECT_POSES: ((len(m.object_names), 7), "f8"), **shapes}
        if m.command_noise is not None:
            f.attrs[schema.COMMAND_NOISE] = json.dumps(m.command_noise)
            shapes = {schema.COMMAND_NOISE: ((56,), "f8"), **shapes}
        f.attrs[schema.DEVICE_CLOCKS] = bool(m.device_clocks)
        if m.device_clocks:
            nc = len(m.camera_names)
            shapes = {schema.IMAGE_DEVICE_T_MS: ((nc,), "f8"), schema.IMAGE_FRAME_NUMBER: ((nc,), "i8"),
                      schema.ARM_CONTROLLER_T_S: ((2,), "f8"), **shapes}  # fmt: skip
        for name, (shape, dtype) in shapes.items():
            g.create_dataset(
                name, shape=(0, *shape), maxshape=(None, *shape), dtype=dtype, chunks=(64, *shape)
            )
        cams = f.create_group(schema.CAMERAS)
        for c in m.camera_names:
            g = cams.create_group(c)
            g.create_dataset("jpeg", shape=(0,), maxshape=(None,), dtype="u1", chunks=(1 << 16,))
            g.create_dataset("end", shape=(0,), maxshape=(None,), dtype="i8", chunks=(256,))
        for path, dim in schema.NATIVE_STREAMS.items():
            s = f.require_group(path)
            s.create_dataset("t_ns", shape=(0,), maxshape=(None,), dtype="i8", chunks=(512,))
            s.create_dataset("value", shape=(0, dim), maxshape=(None, dim), dtype="f8", chunks=(512, dim))
            s.create_dataset("valid", shape=(0,), maxshape=(None,), dtype="?", chunks=(512,))
        f.swmr_mode = True  # from here on a reader (or a crash) always sees a consistent file
        return f

    def _run(self) -> None:
        f = self._file
        frames = f[schema.FRAMES]
        cams = f[schema.CAMERAS]
        n = 0
        ends = dict.fromkeys(self.meta.camera_names, 0)
        last_flush = time.monotonic()
        try:
            while True:
                try:
                    item = self._queue.get(timeout=0.05)
                except queue.Empty:
                    item = None
                if item is not None and item is not _STOP:
                    for cam, fut in zip(self.meta.camera_names, item["jpegs"], strict=True):
                        data = fut.result()
                        jpeg, end = cams[cam]["jpeg"], cams[cam]["end"]
                        start, stop = ends[cam], ends[cam] + data.size
                        jpeg.resize((stop,))
                        jpeg[start:stop] = data
                        end.resize((n + 1,))
                        end[n] = stop
                        ends[cam] = stop
                    for name in schema.frame_dataset_names(frames):  # t_ns last: it marks the frame complete
                        ds = frames[name]
                        ds.resize((n + 1, *ds.shape[1:]))
                        ds[n] = item[name]
                    n += 1
                if item is _STOP or time.monotonic() - last_flush >= self.config.flush_interval_s:
                    self._write_operator(f)
                    f.flush()
                    last_flush = time.monotonic()
                    self._check_free_space(f)
                if item is _STOP:
                    return
        except BaseException as exc:  # surfaced to the producer as RecorderError
            self._error = exc
            self._pool.shutdown(wait=False, cancel_futures=True)
            try:  # release the file now; what was flushed stays recoverable
                f.close()
            except Exception:
                pass

    def _check_free_space(self, f: h5py.File) -> None:
        """Stop before the disk fills: HDF5 cannot always close a file cleanly after ENOSPC."""
        size = self.partial_path.stat().st_size
        grown, self._last_size = size - self._last_size, size
        need = max(self.config.min_free_bytes, 4 * grown)  # room for four more flush intervals
        free = shutil.disk_usage(self.directory).free
        if free < need:
            raise OSError(
                f"disk nearly full: {free / 1e6:.1f} MB free in {self.directory}, recording needs "
                f"{need / 1e6:.1f} MB (flushed up to here; lima-teleop recover keeps it)"
            )

    def _write_operator(self, f: h5py.File) -> None:
        with self._op_lock:
            pending = {k: v for k, v in self._op_pending.items() if v}
            self._op_pending = {k: [] for k in schema.NATIVE_STREAMS}
        for stream, rows in pending.items():
            g = f[stream]
            m, k = g["t_ns"].shape[0], len(rows)
            for name, data in (
                ("value", np.stack([r[1] for r in rows])),
                ("valid", np.array([r[2] for r in rows], bool)),
                ("t_ns", np.array([r[0] for r in rows], np.int64)),
            ):
                ds = g[name]
                ds.resize((m + k, *ds.shape[1:]))
                ds[m:] = data

    def _stop_thread(self) -> None:
        if self._closed:
            return
        self._closed = True
        deadline = time.monotonic() + 30
        while self._thread.is_alive() and time.monotonic() < deadline:
            try:
                self._queue.put(_STOP, timeout=0.1)
                break
            except queue.Full:
                continue
        self._thread.join(timeout=60)
        self._pool.shutdown(wait=True)

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise RecorderError(f"writing {self.partial_path} failed: {self._error}") from self._error


_STOP = object()


def _encode_camera(images, camera: str, quality: int) -> bytes:
    """One camera's JPEG, read from the frame's images on the encoder's thread: images still being
    rendered (:class:`robots.render_pool.FrameImages`) are waited for there, never on the control loop."""
    return encode_jpeg(images[camera], quality)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    try:
        _fsync(path)
    except OSError:
        pass  # some filesystems cannot fsync a directory
