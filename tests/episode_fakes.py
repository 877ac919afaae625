"""Fake observations and episode metadata for recorder tests (imported by several test files)."""

from __future__ import annotations

import numpy as np

from recorder.episode_writer import EpisodeMeta
from robots.rig import Observation

CAMS = ("head", "left_wrist", "right_wrist")


def fake_obs(k: int, size: int = 64, noise: bool = False) -> Observation:
    """A frame whose state encodes ``k``; smooth images (like camera views), or noise (incompressible)."""
    rng = np.random.default_rng(k)
    yy, xx = np.mgrid[0:size, 0:size]
    smooth = np.stack([(xx * 3 + k) % 256, (yy * 2 + 2 * k) % 256, (xx + yy) % 256], axis=-1).astype(np.uint8)
    img = {c: (rng.random((size, size, 3)) * 255).astype(np.uint8) if noise else smooth for c in CAMS}
    t = 1_000_000_000 + k * 33_333_333
    return Observation(
        t_ns=t,
        q=np.full(56, float(k)),
        qd=np.zeros(56),
        images=img,
        image_t_ns=dict.fromkeys(CAMS, t + 1000),
        pose_base_wrist={s: np.array([k, 0, 0, 1, 0, 0, 0.0]) for s in ("left", "right")},
        p_wrist_fingertips={s: np.zeros((5, 3)) for s in ("left", "right")},
    )


META = EpisodeMeta("stack_cup", "stack the cups", 30.0, CAMS, operator="ann", calibration_profile={"x": 1})


def check_inspect_and_export(out, tmp_path, capsys, rig_kind: str) -> None:
    """``lima-teleop inspect`` passes on every episode in ``out`` (naming its rig kind), and ``export``
    writes a LeRobotDataset whose frames hold the recorded actions, unchanged."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from recorder.episode_file import load_episode
    from workflows import teleop_cli as cli

    files = sorted(out.glob("episode_*.h5"))
    for f in files:
        assert cli.main(["inspect", str(f)]) == 0
        assert f"{rig_kind} rig" in capsys.readouterr().out
    lr = tmp_path / "lerobot"
    assert (
        cli.main(["export", str(out), "--format", "lerobot", "--out", str(lr), "--repo-id", "local/t"]) == 0
    )
    ds = LeRobotDataset("local/t", root=lr, video_backend="pyav")
    actions = [load_episode(f, images=False)["action"] for f in files]
    assert ds.num_episodes == len(files) and len(ds) == sum(len(a) for a in actions)
    k = len(actions[0]) // 2
    np.testing.assert_array_equal(ds[k]["action"].numpy(), actions[0][k].astype(np.float32))
