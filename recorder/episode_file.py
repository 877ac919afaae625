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

    def format(self) -> str:
        ok = ("success" if self.success else "failure") if self.success_known else "outcome unknown"
        stages = ", ".join(f"{k}={'yes' if v else 'no'}" for k, v in self.stages.items()) or "none"
        dropped = self.counts.get("dropped_frames", 0)
        return (
            f"{Path(self.path).name}: {self.status}, task {self.task}, {self.frames} frames, "
            f"{self.duration_s:.1f} s, {self.fps_achieved:.1f}/{self.fps_nominal:.0f} fps, "
            f"sync skew {self.max_sync_skew_ms:.1f} ms, dropped {dropped}, late {self.late_frames}, "
            f"{ok}; stages: {stages}; operator samples: {self.operator_samples}"
        )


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
    if version != schema.SCHEMA_VERSION:
        raise EpisodeFormatError(
            f"{path}: schema_version {version}; this toolkit reads {schema.SCHEMA_VERSION}"
        )
    for name, (shape, _) in schema.FRAME_DATASETS.items():
        key = f"{schema.FRAMES}/{name}"
        if key not in f:
            raise EpisodeFormatError(f"{path}: missing dataset '/{key}'")
        if f[key].shape[1:] != shape:
            raise EpisodeFormatError(
                f"{path}: dataset '/{key}' has shape {f[key].shape}, expected (N, {shape})"
            )
    for cam in json.loads(f.attrs["camera_names"]):
        if f"{schema.CAMERAS}/{cam}" not in f:
            raise EpisodeFormatError(f"{path}: missing camera dataset '/{schema.CAMERAS}/{cam}'")


def complete_frames(f: h5py.File) -> int:
    """Frames fully on disk: every per-frame stream has them (t_ns is written last)."""
    lengths = [f[f"{schema.FRAMES}/{n}"].shape[0] for n in schema.FRAME_DATASETS]
    lengths += [f[f"{schema.CAMERAS}/{c}"].shape[0] for c in json.loads(f.attrs["camera_names"])]
    return min(lengths)


def inspect_episode(path: str | Path) -> EpisodeSummary:
    """Validate against the schema and summarize. Raises :class:`EpisodeFormatError` naming the problem."""
    path = Path(path)
    with _open(path, swmr=path.name.endswith(schema.PARTIAL_SUFFIX)) as f:
        _check_layout(f, path)
        n = complete_frames(f)
        lengths = {n_: f[f"{schema.FRAMES}/{n_}"].shape[0] for n_ in schema.FRAME_DATASETS}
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
        )


def load_episode(path: str | Path, images: bool = True) -> dict:
    """All per-frame arrays (and decoded images, (N, H, W, 3) per camera) of a finished episode."""
    path = Path(path)
    with _open(path) as f:
        _check_layout(f, path)
        n = complete_frames(f)
        out: dict = {name: f[f"{schema.FRAMES}/{name}"][:n] for name in schema.FRAME_DATASETS}
        out["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        if images:
            out["images"] = {
                c: np.stack([decode_jpeg(b) for b in f[f"{schema.CAMERAS}/{c}"][:n]])
                for c in json.loads(f.attrs["camera_names"])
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
    """Trim a ``.partial`` episode to its complete frames, mark it recovered, rename it into place."""
    path = Path(path)
    if not path.name.endswith(schema.PARTIAL_SUFFIX):
        raise EpisodeFormatError(f"{path}: not a partial episode (expected a '{schema.PARTIAL_SUFFIX}' file)")
    try:
        with _open(path, "r+") as f:
            _check_layout(f, path)
            n = complete_frames(f)
            for name in schema.FRAME_DATASETS:
                ds = f[f"{schema.FRAMES}/{name}"]
                ds.resize((n, *ds.shape[1:]))
            for c in json.loads(f.attrs["camera_names"]):
                f[f"{schema.CAMERAS}/{c}"].resize((n,))
            for stream in f[schema.OPERATOR]:
                g = f[f"{schema.OPERATOR}/{stream}"]
                m = min(g[d].shape[0] for d in ("t_ns", "value", "valid"))
                for d in ("t_ns", "value", "valid"):
                    g[d].resize((m, *g[d].shape[1:]))
            f.attrs["status"] = schema.STATUS_RECOVERED
            counts = json.loads(f.attrs.get("counts", "{}") or "{}")
            counts["recovered_frames"] = n
            f.attrs["counts"] = json.dumps(counts)
    except EpisodeFormatError as exc:
        return Recovery(str(path), None, 0, f"unrecoverable: {exc}")
    target = path.with_name(path.name[: -len(schema.PARTIAL_SUFFIX)] + schema.FINAL_SUFFIX)
    if target.exists():
        return Recovery(str(path), None, n, f"not renamed: {target.name} already exists")
    os.replace(path, target)
    return Recovery(str(path), str(target), n, f"recovered {n} frames")


def recover_directory(directory: str | Path) -> list[Recovery]:
    return [recover_file(p) for p in sorted(Path(directory).glob(f"*{schema.PARTIAL_SUFFIX}"))]
