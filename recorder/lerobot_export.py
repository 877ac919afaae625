"""Export episodes to a LeRobotDataset through LeRobot's own API (never its format by hand).

Cameras become ``observation.images.<name>`` (video), the 56-vector state ``observation.state``, the
commanded targets ``action``, and the episode's language instruction the frame's task; LeRobot's
dataset class and training scripts then load the result unchanged. Videos are H.264 by default: on this
class of machine LeRobot's default AV1 encoder blocks ``save_episode`` for over a minute per minute of
data (MEASURED.md); pass ``vcodec="libsvtav1"`` for LeRobot's default.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from recorder import schema
from recorder.episode_file import inspect_episode, load_episode
from recorder.errors import EpisodeFormatError
from robots.layout import JOINT_NAMES

ROBOT_TYPE = "lima_bimanual_ur5_sharpawave"


def lerobot_features(camera_names: Sequence[str], image_hw: tuple[int, int]) -> dict:
    h, w = image_hw
    feats: dict = {
        f"observation.images.{c}": {
            "dtype": "video",
            "shape": (h, w, 3),
            "names": ["height", "width", "channels"],
        }
        for c in camera_names
    }
    feats["observation.state"] = {"dtype": "float32", "shape": (56,), "names": list(JOINT_NAMES)}
    feats["action"] = {"dtype": "float32", "shape": (56,), "names": list(JOINT_NAMES)}
    return feats


def export_lerobot(
    episodes: Sequence[str | Path],
    out: str | Path,
    repo_id: str = "local/lima",
    vcodec: str = "h264",
    log: Callable[[str], None] = print,
) -> Path:
    """Write ``episodes`` (finished or recovered episode files) as one LeRobotDataset under ``out``."""
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    paths = [Path(p) for p in episodes]
    if not paths:
        raise EpisodeFormatError("no episodes to export")
    summaries = [inspect_episode(p) for p in paths]
    partial = [s.path for s in summaries if s.status == "recording"]
    if partial:
        raise EpisodeFormatError(
            f"cannot export episodes still being recorded (recover them first): {partial}"
        )
    first = load_episode(paths[0], images=True)
    cams = json.loads(first["attrs"]["camera_names"])
    hw = first["images"][cams[0]].shape[1:3]
    fps = {s.fps_nominal for s in summaries}
    if len(fps) != 1:
        raise EpisodeFormatError(f"episodes have different fps {sorted(fps)}; export them separately")
    fast = vcodec in ("h264", "libx264")
    encoder = RGBEncoderConfig(vcodec=vcodec, preset="ultrafast" if fast else None, crf=18 if fast else 30)
    ds = LeRobotDataset.create(
        repo_id,
        fps=round(fps.pop()),
        features=lerobot_features(cams, hw),
        root=out,
        robot_type=ROBOT_TYPE,
        use_videos=True,
        image_writer_threads=2,
        rgb_encoder=encoder,
    )
    for i, p in enumerate(paths):
        ep = first if i == 0 else load_episode(p, images=True)
        if json.loads(ep["attrs"]["camera_names"]) != cams or ep["images"][cams[0]].shape[1:3] != hw:
            raise EpisodeFormatError(f"{p}: cameras or image size differ from the first episode")
        task = str(ep["attrs"]["instruction"]) or str(ep["attrs"]["task"])
        # a correction recorded after a policy: the frames before the takeover hold the policy's actions,
        # which LeRobot's trainers would take as labels, so the exported episode starts at the takeover
        first_label = int(ep["attrs"].get(schema.LABELS_FROM_FRAME, 0))
        for k in range(first_label, ep["state"].shape[0]):
            frame = {f"observation.images.{c}": ep["images"][c][k] for c in cams}
            frame["observation.state"] = ep["state"][k].astype(np.float32)
            frame["action"] = ep["action"][k].astype(np.float32)
            frame["task"] = task  # add_frame consumes "task": a new dict every frame
            ds.add_frame(frame)
        ds.save_episode()
        kept = ep["state"].shape[0] - first_label
        log(
            f"[export] {p.name}: {kept} frames"
            + (f" (from the takeover at {first_label})" if first_label else "")
        )
    ds.finalize()
    return Path(out)
