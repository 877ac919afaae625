"""Reading, validating and summarizing episode files; recovering the ones a crash left behind."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from recorder import schema
from recorder.errors import EpisodeFormatError
from recorder.image_codec import decode_jpeg


@dataclass
class EpisodeSummary:
    path: str
    status: str
    task: str
    instruction: str
    frames: int
    duration_s: float
    fps_nominal: float
    fps_achieved: float
    max_sync_skew_ms: float  # largest gap between a frame's tick and its camera images
    late_frames: int  # frame intervals longer than 1.5 periods
    counts: dict
    success: bool
    success_known: bool
    stages: dict
    operator_samples: dict[str, int] = field(default_factory=dict)
    servo_samples: int = 0  # joint-state samples at the rig's servo rate
    labels_from_frame: int = 0  # a correction after a policy: the first frame the demonstrator drove
    schema_version: int = schema.SCHEMA_VERSION
    rig_kind: str = ""  # the rig's own ``kind`` (sim, real) from its ``rig`` attribute

    def format(self) -> str:
        ok = ("success" if self.success else "failure") if self.success_known else "outcome unknown"
        stages = ", ".join(f"{k}={'yes' if v else 'no'}" for k, v in self.stages.items()) or "none"
        dropped = self.counts.get("dropped_frames", 0)
        return (
            f"{Path(self.path).name}: {self.status}, {self.rig_kind or 'unknown'} rig, task {self.task}, "
            f"{self.frames} frames, "
            f"{self.duration_s:.1f} s, {self.fps_achieved:.1f}/{self.fps_nominal:.0f} fps, "
            f"sync skew {self.max_sync_skew_ms:.1f} ms, dropped {dropped}, late {self.late_frames}, "
            f"{ok}; stages: {stages}; operator samples: {self.operator_samples}; "
            f"schema v{self.schema_version}"
            + (
                " (labels read one frame on: v1 stored the observation after each command)"
                if schema.label_shift(self.schema_version)
                else ""
            )
            + (
                f"; a correction: labels from frame {self.labels_from_frame}"
                if self.labels_from_frame
                else ""
            )
        )


def _rig_kind(text) -> str:
    try:
        rig = json.loads(text)
    except (TypeError, ValueError):
        return ""
    return str(rig.get("kind", "")) if isinstance(rig, dict) else ""


def _open(path: Path, mode: str = "r", swmr: bool = False) -> h5py.File:
    if not path.exists():
        raise EpisodeFormatError(f"{path}: no such file")
    try:
        return h5py.File(path, mode, swmr=swmr) if mode == "r" else h5py.File(path, mode)
    except OSError as exc:
        raise EpisodeFormatError(f"{path}: not a readable HDF5 file (truncated or corrupt?): {exc}") from None


def _check_layout(f: h5py.File, path: Path) -> None:
    for a in schema.REQUIRED_ATTRS:
        if a not in f.attrs:
            raise EpisodeFormatError(f"{path}: missing root attribute '{a}'")
    if f.attrs["schema"] != schema.SCHEMA:
        raise EpisodeFormatError(
            f"{path}: attribute 'schema' is {f.attrs['schema']!r}, not {schema.SCHEMA!r}"
        )
    version = int(f.attrs["schema_version"])
    if version not in schema.READABLE_VERSIONS:
        raise EpisodeFormatError(
            f"{path}: schema_version {version}; this toolkit reads versions {schema.READABLE_VERSIONS}"
        )
    for name, (shape, _) in schema.FRAME_DATASETS.items():
        key = f"{schema.FRAMES}/{name}"
        if key not in f:
            raise EpisodeFormatError(f"{path}: missing dataset '/{key}'")
        if f[key].shape[1:] != shape:
            raise EpisodeFormatError(
                f"{path}: dataset '/{key}' has shape {f[key].shape}, expected (N, {shape})"
            )
    key = f"{schema.FRAMES}/{schema.OBJECT_POSES}"
    if key in f:
        names = json.loads(f.attrs.get(schema.OBJECT_NAMES, "[]"))
        if f[key].shape[1:] != (len(names), 7):
            raise EpisodeFormatError(
                f"{path}: dataset '/{key}' has shape {f[key].shape}, expected (N, {len(names)}, 7) "
                f"for the {len(names)} names in attribute '{schema.OBJECT_NAMES}'"
            )
    for cam in json.loads(f.attrs["camera_names"]):
        for d in ("jpeg", "end"):
            if f"{schema.CAMERAS}/{cam}/{d}" not in f:
                raise EpisodeFormatError(f"{path}: missing camera dataset '/{schema.CAMERAS}/{cam}/{d}'")


def complete_frames(f: h5py.File) -> int:
    """Frames fully on disk: every per-frame stream has them (t_ns is written last)."""
    lengths = [f[f"{schema.FRAMES}/{n}"].shape[0] for n in schema.frame_dataset_names(f[schema.FRAMES])]
    for c in json.loads(f.attrs["camera_names"]):
        end, size = f[f"{schema.CAMERAS}/{c}/end"], f[f"{schema.CAMERAS}/{c}/jpeg"].shape[0]
        k = end.shape[0]
        while k > 0 and end[k - 1] > size:  # index written ahead of its bytes: not complete
            k -= 1
        lengths.append(k)
    return min(lengths)


def camera_frames(f: h5py.File, camera: str, n: int) -> list[np.ndarray]:
    """The first ``n`` JPEG files of a camera."""
    end = f[f"{schema.CAMERAS}/{camera}/end"][:n]
    data = f[f"{schema.CAMERAS}/{camera}/jpeg"][: int(end[-1]) if n else 0]
    starts = np.concatenate([[0], end[:-1]])
    return [data[a:b] for a, b in zip(starts, end, strict=True)]


def inspect_episode(path: str | Path) -> EpisodeSummary:
    """Validate against the schema and summarize. Raises :class:`EpisodeFormatError` naming the problem."""
    path = Path(path)
    with _open(path, swmr=path.name.endswith(schema.PARTIAL_SUFFIX)) as f:
        _check_layout(f, path)
        n = complete_frames(f)
        lengths = {
            n_: f[f"{schema.FRAMES}/{n_}"].shape[0] for n_ in schema.frame_dataset_names(f[schema.FRAMES])
        }
        if f.attrs["status"] != schema.STATUS_RECORDING and len(set(lengths.values())) != 1:
            raise EpisodeFormatError(f"{path}: per-frame datasets disagree in length: {lengths}")
        t = f[f"{schema.FRAMES}/t_ns"][:n]
        img_t = f[f"{schema.FRAMES}/image_t_ns"][:n]
        for name in ("state", "action"):
            arr = f[f"{schema.FRAMES}/{name}"][:n]
            if not np.all(np.isfinite(arr)):
                raise EpisodeFormatError(f"{path}: dataset '/frames/{name}' holds non-finite values")
        if n > 1 and np.any(np.diff(t) <= 0):
            raise EpisodeFormatError(f"{path}: frame time stamps are not increasing")
        fps = float(f.attrs["fps"])
        duration = (t[-1] - t[0]) * 1e-9 if n > 1 else 0.0
        skew = float(np.abs(img_t - t[:, None]).max() * 1e-6) if n else 0.0
        late = int(np.sum(np.diff(t) > 1.5e9 / fps)) if n > 1 else 0
        op = {k: int(f[f"{schema.OPERATOR}/{k}/t_ns"].shape[0]) for k in f.get(schema.OPERATOR, {})}
        servo = sum(
            int(f[f"{schema.RIG}/{k}/t_ns"].shape[0])
            for k in ("servo_state", *schema.SERVO_STREAMS)
            if f"{schema.RIG}/{k}/t_ns" in f
        )
        return EpisodeSummary(
            path=str(path),
            status=str(f.attrs["status"]),
            task=str(f.attrs["task"]),
            instruction=str(f.attrs["instruction"]),
            frames=n,
            duration_s=duration,
            fps_nominal=fps,
            fps_achieved=(n - 1) / duration if duration > 0 else 0.0,
            max_sync_skew_ms=skew,
            late_frames=late,
            counts=json.loads(f.attrs.get("counts", "{}")),
            success=bool(f.attrs.get("success", False)),
            success_known=bool(f.attrs.get("success_known", False)),
            stages=json.loads(f.attrs.get("stages", "{}")),
            operator_samples=op,
            servo_samples=servo,
            labels_from_frame=int(f.attrs.get(schema.LABELS_FROM_FRAME, 0)),
            schema_version=int(f.attrs["schema_version"]),
            rig_kind=_rig_kind(f.attrs.get("rig", "{}")),
        )


def file_label_shift(f: h5py.File) -> int:
    """The open episode file's :func:`recorder.schema.label_shift`."""
    return schema.label_shift(int(f.attrs["schema_version"]))


def aligned_labels_from(labels_from_frame: int, shift: int) -> int:
    """A file's ``labels_from_frame`` in aligned frames: the first observation whose next command is the
    demonstrator's (one frame earlier in a version-1 file, whose commands are stored one frame late)."""
    return max(0, labels_from_frame - shift)


def load_episode(path: str | Path, images: bool = True, aligned: bool = True) -> dict:
    """All per-frame arrays (and decoded images, (N, H, W, 3) per camera) of a finished episode.

    ``aligned`` (the default): frame ``t`` pairs the observation at tick ``t`` with the command issued
    after it, whatever the file's schema version (a version-1 file loses its first command, issued before
    any observation, and its last observation, which no command followed). ``aligned=False``: the
    arrays as stored. ``out["schema_version"]`` and ``out["label_shift"]`` say which it was."""
    path = Path(path)
    with _open(path) as f:
        _check_layout(f, path)
        n = complete_frames(f)
        shift = file_label_shift(f) if aligned else 0
        m = max(n - shift, 0)  # aligned frames
        frames = f[schema.FRAMES]
        out: dict = {
            name: frames[name][shift:n] if name == "action" else frames[name][:m]
            for name in schema.frame_dataset_names(frames)
        }
        out["schema_version"] = int(f.attrs["schema_version"])
        out["label_shift"] = shift
        out[schema.OBJECT_NAMES] = json.loads(f.attrs.get(schema.OBJECT_NAMES, "[]"))
        out["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        if shift and schema.LABELS_FROM_FRAME in out["attrs"]:
            out["attrs"][schema.LABELS_FROM_FRAME] = aligned_labels_from(
                int(out["attrs"][schema.LABELS_FROM_FRAME]), shift
            )
        if images:
            out["images"] = {
                c: np.stack([decode_jpeg(b) for b in camera_frames(f, c, m)])
                for c in json.loads(f.attrs["camera_names"])
            }
        servo = f"{schema.RIG}/servo_state"
        out["servo_state"] = (
            {d: f[f"{servo}/{d}"][:] for d in ("t_ns", "value", "valid")} if servo in f else None
        )
        out["arm_servo"] = {
            k.split("_", 1)[1]: {d: f[f"{schema.RIG}/{k}/{d}"][:] for d in ("t_ns", "value", "valid")}
            for k in schema.SERVO_STREAMS
            if f"{schema.RIG}/{k}" in f
        }
        out["operator"] = {
            k: {d: f[f"{schema.OPERATOR}/{k}/{d}"][:] for d in ("t_ns", "value", "valid")}
            for k in f[schema.OPERATOR]
        }
        return out


@dataclass
class Recovery:
    source: str
    result: str | None  # the recovered file, or None when it could not be recovered
    frames: int
    message: str


def recover_file(path: str | Path) -> Recovery:
    """Copy a ``.partial`` episode's complete frames into a finished file marked ``recovered``.

    A crashed SWMR writer leaves the file flagged as open for writing; a SWMR reader can still open it,
    so the data is read that way and written to a new file (``.h5``), which is verified before the
    partial file is removed. Nothing in the partial file is modified.
    """
    path = Path(path)
    if not path.name.endswith(schema.PARTIAL_SUFFIX):
        raise EpisodeFormatError(f"{path}: not a partial episode (expected a '{schema.PARTIAL_SUFFIX}' file)")
    target = path.with_name(path.name[: -len(schema.PARTIAL_SUFFIX)] + schema.FINAL_SUFFIX)
    if target.exists():
        return Recovery(str(path), None, 0, f"not recovered: {target.name} already exists")
    tmp = target.with_name(target.name + ".recovering")
    try:
        with _open(path, "r", swmr=True) as src:
            _check_layout(src, path)
            n = complete_frames(src)
            with h5py.File(tmp, "w", libver="latest") as dst:
                for k, v in src.attrs.items():
                    dst.attrs[k] = v
                for group in (schema.FRAMES, schema.CAMERAS, schema.OPERATOR, schema.RIG):
                    if group in src:
                        src.copy(src[group], dst, name=group)
                for name in schema.frame_dataset_names(dst[schema.FRAMES]):
                    ds = dst[f"{schema.FRAMES}/{name}"]
                    ds.resize((n, *ds.shape[1:]))
                for c in json.loads(src.attrs["camera_names"]):
                    end = dst[f"{schema.CAMERAS}/{c}/end"]
                    end.resize((n,))
                    dst[f"{schema.CAMERAS}/{c}/jpeg"].resize((int(end[n - 1]) if n else 0,))
                for stream in (p for p in schema.NATIVE_STREAMS if p in dst):
                    g = dst[stream]
                    m = min(g[d].shape[0] for d in ("t_ns", "value", "valid"))
                    for d in ("t_ns", "value", "valid"):
                        g[d].resize((m, *g[d].shape[1:]))
                dst.attrs["status"] = schema.STATUS_RECOVERED
                counts = json.loads(src.attrs.get("counts", "{}") or "{}")
                counts["recovered_frames"] = n
                dst.attrs["counts"] = json.dumps(counts)
        inspect_episode(tmp)  # verify before anything is removed
    except (EpisodeFormatError, OSError, KeyError, RuntimeError) as exc:  # h5py raises RuntimeError on ENOSPC
        tmp.unlink(missing_ok=True)
        return Recovery(str(path), None, 0, f"not recovered (the partial file is untouched): {exc}")
    os.replace(tmp, target)
    path.unlink()
    return Recovery(str(path), str(target), n, f"recovered {n} frames")


def recover_directory(directory: str | Path) -> list[Recovery]:
    return [recover_file(p) for p in sorted(Path(directory).glob(f"*{schema.PARTIAL_SUFFIX}"))]
