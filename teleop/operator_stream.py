"""Recorded operator streams: JSON Lines, one sample per line, at the devices' native timing.

    {"format": "lima-operator-stream", "version": 1, "operator": "...", "created": "..."}   (header)
    {"t_ns": 0, "kind": "wrist", "side": "left", "pose": [x, y, z, qw, qx, qy, qz], "valid": true}
    {"t_ns": 4166667, "kind": "glove", "side": "right", "angles_deg": [20 floats], "valid": true}
    {"t_ns": 5000000, "kind": "clutch", "engaged": true}
    {"t_ns": 9000000, "kind": "marker", "label": "fist"}          (calibration pose boundaries)

``t_ns`` is nanoseconds since the start of the stream (host receipt time). Glove angles stay in the
Manus SDK's degrees on disk, as the glove reports them; readers convert to radians.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from retarget.operator_frame import N_GLOVE, SIDES
from teleop.errors import StreamFormatError

FORMAT = "lima-operator-stream"
VERSION = 1
KINDS = ("wrist", "glove", "clutch", "marker")


@dataclass(frozen=True)
class StreamSample:
    t_ns: int
    kind: str
    side: str | None = None
    pose: np.ndarray | None = None  # wrist: (7,)
    angles_deg: np.ndarray | None = None  # glove: (20,)
    valid: bool = True
    engaged: bool | None = None  # clutch
    label: str | None = None  # marker

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"t_ns": int(self.t_ns), "kind": self.kind}
        if self.side is not None:
            d["side"] = self.side
        if self.pose is not None:
            d["pose"] = [float(v) for v in self.pose]
        if self.angles_deg is not None:
            d["angles_deg"] = [float(v) for v in self.angles_deg]
        if self.kind in ("wrist", "glove"):
            d["valid"] = bool(self.valid)
        if self.engaged is not None:
            d["engaged"] = bool(self.engaged)
        if self.label is not None:
            d["label"] = self.label
        return d


def _parse(obj: Any, where: str) -> StreamSample:
    if not isinstance(obj, dict):
        raise StreamFormatError(f"{where}: expected a JSON object")
    t, kind = obj.get("t_ns"), obj.get("kind")
    if not isinstance(t, int) or t < 0:
        raise StreamFormatError(f"{where}: field 't_ns' must be a non-negative integer, got {t!r}")
    if kind not in KINDS:
        raise StreamFormatError(f"{where}: field 'kind' must be one of {KINDS}, got {kind!r}")
    side = obj.get("side")
    if kind in ("wrist", "glove") and side not in SIDES:
        raise StreamFormatError(f"{where}: field 'side' must be 'left' or 'right', got {side!r}")
    if kind == "wrist":
        pose = np.asarray(obj.get("pose"), dtype=float)
        if pose.shape != (7,):
            raise StreamFormatError(f"{where}: field 'pose' must have 7 numbers, got shape {pose.shape}")
        return StreamSample(t, kind, side, pose=pose, valid=bool(obj.get("valid", True)))
    if kind == "glove":
        ang = np.asarray(obj.get("angles_deg"), dtype=float)
        if ang.shape != (N_GLOVE,):
            raise StreamFormatError(
                f"{where}: field 'angles_deg' must have {N_GLOVE} numbers, got shape {ang.shape}"
            )
        return StreamSample(t, kind, side, angles_deg=ang, valid=bool(obj.get("valid", True)))
    if kind == "clutch":
        if not isinstance(obj.get("engaged"), bool):
            raise StreamFormatError(f"{where}: field 'engaged' must be true or false")
        return StreamSample(t, kind, engaged=obj["engaged"])
    if not isinstance(obj.get("label"), str):
        raise StreamFormatError(f"{where}: field 'label' must be a string")
    return StreamSample(t, kind, label=obj["label"])


HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def read_stream(path: str | Path) -> tuple[dict[str, Any], list[StreamSample]]:
    """(header, samples sorted by time) of a JSONL operator recording or of a recorded episode file
    (which keeps every raw operator sample). Raises :class:`StreamFormatError` naming the file and,
    for JSONL, the line."""
    path = Path(path)
    if not path.is_file():
        raise StreamFormatError(f"operator stream {str(path)!r} does not exist")
    with open(path, "rb") as f:
        head = f.read(8)
    if head == HDF5_MAGIC:
        return _read_episode_stream(path)
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise StreamFormatError(
            f"{path}: neither an operator recording (JSONL text, format {FORMAT}) nor an episode file (HDF5)"
        ) from None
    if not lines:
        raise StreamFormatError(f"{path}: empty file")
    try:
        header = json.loads(lines[0])
    except json.JSONDecodeError as exc:
        raise StreamFormatError(f"{path}:1: header is not JSON ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise StreamFormatError(f"{path}:1: not a {FORMAT} file (header 'format' missing or different)")
    if header.get("version") != VERSION:
        raise StreamFormatError(f"{path}:1: version {header.get('version')!r}; this toolkit reads {VERSION}")
    samples = []
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise StreamFormatError(f"{path}:{i}: not JSON ({exc})") from None
        samples.append(_parse(obj, f"{path}:{i}"))
    samples.sort(key=lambda s: s.t_ns)
    return header, samples


def _read_episode_stream(path: Path) -> tuple[dict[str, Any], list[StreamSample]]:
    """The raw operator streams of an episode file, as the samples a JSONL recording would hold."""
    from recorder.episode_file import load_episode
    from recorder.errors import EpisodeFormatError

    try:
        ep = load_episode(path, images=False)
    except EpisodeFormatError as exc:
        raise StreamFormatError(f"{path}: not a readable episode file ({exc})") from None
    streams = ep.get("operator") or {}
    if not any(len(v["t_ns"]) for v in streams.values()):
        raise StreamFormatError(
            f"{path}: the episode holds no operator samples (a policy or a replay drove it)"
        )
    samples: list[StreamSample] = []
    for name, d in streams.items():
        kind, _, side = name.partition("_")
        for t, v, ok in zip(d["t_ns"], d["value"], d["valid"], strict=True):
            if kind == "wrist":
                samples.append(StreamSample(int(t), "wrist", side, pose=v.copy(), valid=bool(ok)))
            elif kind == "glove":  # stored in radians, as the operator state holds them
                samples.append(StreamSample(int(t), "glove", side, angles_deg=np.rad2deg(v), valid=bool(ok)))
            elif kind == "clutch":
                samples.append(StreamSample(int(t), "clutch", engaged=bool(np.ravel(v)[0] > 0.5)))
    samples.sort(key=lambda s: s.t_ns)
    attrs = ep["attrs"]
    header = {"format": FORMAT, "version": VERSION, "operator": str(attrs.get("operator", "unknown")),
              "source": str(path), "created": str(attrs.get("started_at", ""))}  # fmt: skip
    return header, samples


class StreamWriter:
    """Appends samples to a stream file; line-buffered so a crash loses at most the last line."""

    def __init__(self, path: str | Path, operator: str = "unknown", **header: Any):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", buffering=1)
        head = {
            "format": FORMAT,
            "version": VERSION,
            "operator": operator,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        self._f.write(json.dumps({**head, **header}) + "\n")

    def write(self, sample: StreamSample) -> None:
        self._f.write(json.dumps(sample.to_json()) + "\n")

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> StreamWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def iter_kind(samples: list[StreamSample], kind: str) -> Iterator[StreamSample]:
    return (s for s in samples if s.kind == kind)
