"""The training-side reader: windows over a directory of episodes.

Each item is one time step ``t`` of one episode: the current camera views, the 56-vector state, the
action chunk ``t .. t+K-1`` (padded past the episode's end by repeating its last action, with a mask,
as LeRobot does), the future views at ``t + offset`` for each future offset (clamped to the last frame),
and the language instruction. Items start at the episode's ``labels_from_frame``: in a correction
recorded after a policy drove the rig, the earlier frames' actions are the policy's, not labels (their
views and states still serve as context). Normalization statistics (mean, std, min, max of state and
action) come from all frames. Arrays are numpy; a training loop wraps the dataset in
``torch.utils.data.DataLoader``.

Episodes are checked when the dataset is built, so bad data fails before training starts: missing
streams, wrong dimensions, unfinished files and episodes shorter than one chunk are named.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np

from recorder import schema
from recorder.episode_file import aligned_labels_from, complete_frames, file_label_shift, inspect_episode
from recorder.errors import EpisodeFormatError
from recorder.image_codec import decode_jpeg
from robots.errors import ConfigError


@dataclass(frozen=True)
class WindowConfig:
    chunk: int = 32  # action horizon K
    future_offsets: tuple[int, ...] = (32,)  # frames ahead of t whose views are returned as "future"
    cameras: tuple[str, ...] | None = None  # None: every camera of the episodes
    image_size: int | None = None  # square resize of every view; None: as recorded

    def __post_init__(self) -> None:
        if self.chunk < 1:
            raise ConfigError(f"chunk must be >= 1, got {self.chunk}")
        if any(o < 1 for o in self.future_offsets):
            raise ConfigError(f"future_offsets must be >= 1, got {self.future_offsets}")


@dataclass
class NormStats:
    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return (x - self.mean) / self.std

    def unnormalize(self, x: np.ndarray) -> np.ndarray:
        return x * self.std + self.mean

    def to_json(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("mean", "std", "min", "max")}


def _stats(x: np.ndarray) -> NormStats:
    std = x.std(axis=0)
    return NormStats(x.mean(axis=0), np.where(std < 1e-6, 1.0, std), x.min(axis=0), x.max(axis=0))


class EpisodeDataset:
    """Windows of (views, state, action chunk, future views, instruction) over finished episodes."""

    def __init__(self, directory: str | Path, config: WindowConfig | None = None):
        self.config = config or WindowConfig()
        self.directory = Path(directory)
        paths = sorted(self.directory.glob(f"episode_*{schema.FINAL_SUFFIX}"))
        if not paths:
            raise EpisodeFormatError(f"{self.directory}: no finished episodes (episode_*.h5)")
        self.paths = paths
        self.episodes: list[dict] = []
        cams = None
        for p in paths:
            s = inspect_episode(p)
            usable = s.frames - schema.label_shift(s.schema_version)
            if usable < self.config.chunk:
                raise EpisodeFormatError(
                    f"{p}: {usable} labelled frames, shorter than one action chunk ({self.config.chunk})"
                )
            with h5py.File(p, "r") as f:
                ep_cams = json.loads(f.attrs["camera_names"])
                want = list(self.config.cameras) if self.config.cameras else ep_cams
                missing = [c for c in want if c not in ep_cams]
                if missing:
                    raise EpisodeFormatError(f"{p}: missing camera streams {missing}")
                if cams is None:
                    cams = want
                # frame t: the observation at tick t and the command issued after it (a version-1 file
                # stores that command one frame late: recorder.schema.label_shift)
                shift = file_label_shift(f)
                n = complete_frames(f) - shift
                state = f[f"{schema.FRAMES}/state"][:n]
                action = f[f"{schema.FRAMES}/action"][shift : n + shift]
                if state.shape[1:] != (56,) or action.shape[1:] != (56,):
                    raise EpisodeFormatError(
                        f"{p}: state/action must be (N, 56), got {state.shape}, {action.shape}"
                    )
                ends = {c: f[f"{schema.CAMERAS}/{c}/end"][:n] for c in cams}
                # the task objects' positions at each frame, where the rig knew them (the simulation):
                # a training-time target only (an auxiliary read-out), never a policy input at run time
                objects = None
                if schema.OBJECT_POSES in f[schema.FRAMES]:
                    poses = f[f"{schema.FRAMES}/{schema.OBJECT_POSES}"][:n]  # (n, objects, 7)
                    objects = np.ascontiguousarray(poses[:, :, :3].reshape(n, -1), dtype=np.float32)
                # measured joint velocities (a schema field; None in files written without it): an
                # optional policy input that tells a moving arm from a resting one at the same q
                velocity = None
                if "velocity" in f[schema.FRAMES]:
                    velocity = f[f"{schema.FRAMES}/velocity"][:n]
                labels_from = aligned_labels_from(int(f.attrs.get(schema.LABELS_FROM_FRAME, 0)), shift)
                if not 0 <= labels_from <= n - 1:
                    raise EpisodeFormatError(f"{p}: labels_from_frame {labels_from} outside its {n} frames")
                self.episodes.append(
                    {"path": p, "n": n, "state": state, "action": action, "ends": ends, "label_shift": shift,
                     "instruction": str(f.attrs["instruction"]), "task": str(f.attrs["task"]),
                     "fps": float(f.attrs["fps"]), "labels_from": labels_from,
                     "objects": objects, "velocity": velocity}
                )  # fmt: skip
        self.cameras = tuple(cams or ())
        self.index = [(e, t) for e, ep in enumerate(self.episodes) for t in range(ep["labels_from"], ep["n"])]
        self.state_stats = _stats(np.concatenate([ep["state"] for ep in self.episodes]))
        self.action_stats = _stats(np.concatenate([ep["action"] for ep in self.episodes]))
        self._files: dict[int, h5py.File] = {}

    def __len__(self) -> int:
        return len(self.index)

    def _file(self, e: int) -> h5py.File:
        f = self._files.get(e)
        if f is None:
            f = self._files[e] = h5py.File(self.episodes[e]["path"], "r")
        return f

    def view(self, e: int, cam: str, t: int) -> np.ndarray:
        """Frame ``t`` of episode ``e`` from camera ``cam``: (H, W, 3) uint8, resized as configured."""
        ends = self.episodes[e]["ends"][cam]
        start = int(ends[t - 1]) if t > 0 else 0
        img = decode_jpeg(self._file(e)[f"{schema.CAMERAS}/{cam}/jpeg"][start : int(ends[t])])
        size = self.config.image_size
        if size is not None and img.shape[:2] != (size, size):
            img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        return img

    def future_frames(self, i: int) -> list[int]:
        """The frame indices of item ``i``'s future views, one per future offset (clamped to the end)."""
        e, t = self.index[i]
        return [min(t + o, self.episodes[e]["n"] - 1) for o in self.config.future_offsets]

    def arrays(self, i: int) -> dict:
        """Item ``i`` without its views: state, action chunk (padded), pad mask, instruction, e, t."""
        e, t = self.index[i]
        ep, K = self.episodes[e], self.config.chunk
        idx = np.minimum(np.arange(t, t + K), ep["n"] - 1)
        objects, velocity = ep.get("objects"), ep.get("velocity")
        return {
            **({} if objects is None else {"objects": objects[t]}),
            **({} if velocity is None else {"velocity": velocity[t]}),
            "state": ep["state"][t],
            "action": ep["action"][idx],
            "action_is_pad": np.arange(t, t + K) >= ep["n"],
            "instruction": ep["instruction"],
            "episode": e,
            "t": t,
        }

    def __getitem__(self, i: int) -> dict:
        e, t = self.index[i]
        return {
            "images": {c: self.view(e, c, t) for c in self.cameras},
            "future_images": {
                c: np.stack([self.view(e, c, f) for f in self.future_frames(i)]) for c in self.cameras
            },
            **self.arrays(i),
        }

    @property
    def object_dims(self) -> int:
        """Coordinates of the recorded object positions per frame (3 per object); 0 unless every
        episode has them, with the same objects."""
        dims = {None if ep.get("objects") is None else ep["objects"].shape[1] for ep in self.episodes}
        return dims.pop() if len(dims) == 1 and None not in dims else 0

    def stats_json(self) -> dict:
        return {"state": self.state_stats.to_json(), "action": self.action_stats.to_json()}

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()

    def __getstate__(self) -> dict:  # DataLoader workers open their own file handles
        d = self.__dict__.copy()
        d["_files"] = {}
        return d
