"""lima check: a run's chunks on recorded frames against the recorded chunks and holding still."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lima.trainer import TrainConfig, train
from recorder.dataset import EpisodeDataset, WindowConfig
from workflows.open_loop import PARTS, open_loop_check

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def run(episodes_128, tmp_path_factory):
    tc = TrainConfig(
        steps=4,
        batch_size=2,
        warmup_steps=2,
        decay_steps=4,
        num_workers=0,
        checkpoint_every=100,
        tokenizer_steps=2,
    )
    return train(episodes_128, tmp_path_factory.mktemp("check") / "run", "tiny", tc, progress=False)


def test_the_check_compares_with_holding_still_on_the_sampled_frames(run, episodes_128, monkeypatch):
    from lima.policy import Policy

    told: list[str | None] = []
    reset = Policy.reset

    def spy(self, instruction=None, seed=0):
        told.append(instruction)
        reset(self, instruction, seed)

    monkeypatch.setattr(Policy, "reset", spy)
    report = open_loop_check(run, episodes_128, samples=5, seed=3)
    # each frame is judged under the instruction it was recorded with (an empty one changes the chunks),
    # once with a fresh intent and once with the intent of 16 steps before, as the runtime hands it
    assert told == ["Use the right hand to grasp the red cup and stack it into the blue cup."] * 10
    assert set(report.aged) == {16} and np.isfinite(report.aged[16]["right_wrist_cm"])
    assert "intent 16 steps old" in report.format_table()
    assert report.samples == 5 and set(report.policy_error) == set(PARTS)
    # the hold-still figure, recomputed from the same frames by hand
    ds = EpisodeDataset(episodes_128, WindowConfig(chunk=32, future_offsets=(32,), image_size=128))
    picks = np.random.default_rng(3).choice(len(ds), size=5, replace=False)
    right = PARTS["right_arm"]
    hold = np.mean(
        [np.abs(ds[int(i)]["state"][None, right] - ds[int(i)]["action"][:, right]).mean() for i in picks]
    )
    assert report.hold_error["right_arm"] == pytest.approx(hold, rel=1e-9)
    assert all(np.isfinite(v) and v >= 0 for v in report.policy_error.values())
    assert "policy / hold" in report.format_table()
    # Stack Cup leaves the left arm where it is: nothing to predict there, so no ratio
    assert report.hold_error["left_arm"] == 0.0 and np.isnan(report.ratio("left_arm"))
    assert "| left_arm |" in report.format_table() and "does not move" in report.format_table()
    # in Cartesian terms too: the left wrist stays put, the right one moves while the policy is judged
    assert report.wrist_hold_cm["left"] == pytest.approx(0.0, abs=1e-6)
    assert report.wrist_hold_cm["right"] > 0 and np.isfinite(report.wrist_error_cm["right"])
    assert "| right | " in report.format_table()
    with pytest.raises(ValueError, match="samples"):
        open_loop_check(run, episodes_128, samples=0)


def test_lima_check_prints_the_table_and_names_bad_data(run, episodes_128, tmp_path):
    ok = subprocess.run(
        [str(BIN / "lima"), "check", "--policy", str(run), "--data", str(episodes_128), "--samples", "3"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert "| right_arm |" in ok.stdout and "on 3 recorded frames" in ok.stdout
    bad = subprocess.run(
        [str(BIN / "lima"), "check", "--policy", str(run), "--data", str(tmp_path)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "no finished episodes" in bad.stderr


def test_a_run_that_takes_joint_velocities_is_checked_with_an_aged_intent_too(episodes_64, tmp_path):
    from lima.configuration_lima import preset

    cfg = preset("tiny", image_size=64, patch=2, chunk=8, coarse_steps=4, refiner_arch="chunk_mlp",
                 chunk_hidden=64, velocity_input=True, intent_lag=4)  # fmt: skip
    tc = TrainConfig(steps=2, batch_size=2, warmup_steps=1, decay_steps=2, num_workers=0, tokenizer_steps=2)
    run = train(episodes_64, tmp_path / "run", cfg, tc, progress=False)
    report = open_loop_check(run, episodes_64, samples=3, intent_ages=(4,))
    # the older frame and this one both reach the policy with their measured velocities
    assert set(report.aged[4]) == {"left_wrist_cm", "right_wrist_cm"}
    assert all(np.isfinite(v) for v in report.aged[4].values())
