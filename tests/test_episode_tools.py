"""Replay on the simulated rig and LeRobot export of recorded episodes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from recorder.episode_file import load_episode
from recorder.lerobot_export import export_lerobot
from teleop.replay import replay_episode

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    out = tmp_path_factory.mktemp("episodes")
    r = subprocess.run(
        [str(BIN / "lima-teleop"), "record", "--episodes", "2", "--seconds", "1.5", "--out", str(out),
         "--image-size", "64", "--seed", "7"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    return sorted(out.glob("episode_*.h5"))


def test_replay_reproduces_recorded_states(episodes):
    report = replay_episode(episodes[1])
    assert report.frames == 45
    # same seed, same actions, deterministic physics: the states come back (to float precision)
    assert report.arm_error_max_rad < 1e-6 and report.hand_error_max_rad < 1e-6, report.format()
    r = subprocess.run(
        [str(BIN / "lima-teleop"), "replay", str(episodes[0])], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0 and "replayed 45 frames" in r.stdout


def test_lerobot_export_loads_in_lerobot_unchanged(episodes, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = export_lerobot(episodes, tmp_path / "lr", repo_id="local/lima_test", log=lambda _: None)
    ds = LeRobotDataset("local/lima_test", root=out, video_backend="pyav")
    assert ds.num_episodes == 2 and len(ds) == 90
    assert set(ds.meta.camera_keys) == {
        f"observation.images.{c}" for c in ("head", "left_wrist", "right_wrist")
    }
    ep0 = load_episode(episodes[0])
    offset = 0
    for ep_path in episodes:
        ep = ep0 if ep_path == episodes[0] else load_episode(ep_path)
        for k in (0, 17, 44):
            item = ds[offset + k]
            np.testing.assert_array_equal(
                item["observation.state"].numpy(), ep["state"][k].astype(np.float32)
            )
            np.testing.assert_array_equal(item["action"].numpy(), ep["action"][k].astype(np.float32))
            assert item["task"] == ep["attrs"]["instruction"]
            for cam in ("head", "right_wrist"):
                got = (item[f"observation.images.{cam}"].permute(1, 2, 0).numpy() * 255).astype(float)
                ref = ep["images"][cam][k].astype(float)
                psnr = 10 * np.log10(255**2 / max(np.mean((got - ref) ** 2), 1e-9))
                assert psnr > 28, f"{cam} frame {k}: H.264 (crf 18) vs the recorded JPEG, PSNR {psnr:.1f} dB"
        offset += ep["state"].shape[0]


def test_export_cli_rejects_a_missing_folder(tmp_path):
    cmd = [str(BIN / "lima-teleop"), "export", str(tmp_path), "--format", "lerobot"]
    r = subprocess.run([*cmd, "--out", str(tmp_path / "o")], capture_output=True, text=True, check=False)
    assert r.returncode == 2 and "no finished episodes" in r.stderr
