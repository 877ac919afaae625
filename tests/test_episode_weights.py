"""Episode weights: which windows a DAgger round's training draws more often, and how often."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lima.episode_weights import check_episode_weights, parse_episode_weight, window_weights
from lima.trainer import TrainConfig, resolve_preset, setup_run, train, training_loader
from robots.errors import ConfigError

PATHS = [
    "d/episode_demo_000000.h5",
    "d/episode_fix_round1_job0_000000.h5",
    "d/episode_fix_round2_job1_000003.h5",
]
INDEX = [(0, 0), (0, 1), (1, 5), (2, 7), (2, 8)]


def test_each_window_gets_its_episodes_first_matching_weight_and_one_elsewhere():
    w = window_weights(PATHS, INDEX, [("episode_fix_round2_*", 5.0), ("episode_fix_*", 3.0)])
    np.testing.assert_array_equal(w, [1.0, 1.0, 3.0, 5.0, 5.0])


def test_a_pattern_that_matches_no_episode_is_refused_by_name():
    with pytest.raises(ConfigError, match="episode_fx_"):
        window_weights(PATHS, INDEX, [("episode_fx_*", 3.0)])


@pytest.mark.parametrize(
    "bad",
    [[("episode_fix_*", 0.0)], [("episode_fix_*", -1.0)], [("episode_fix_*", float("nan"))],
     [("episode_fix_*", float("inf"))], [("episode_fix_*", "3")], [("episode_fix_*", True)], [("", 2.0)],
     [("episode_fix_*", 2.0), ("episode_fix_*", 3.0)], "episode_fix_*=3", [("episode_fix_*",)]],
)  # fmt: skip
def test_malformed_weights_are_refused(bad):
    with pytest.raises(ConfigError):
        check_episode_weights(bad)
    with pytest.raises(ConfigError):
        TrainConfig(episode_weights=bad)


def test_the_command_line_form_parses_and_is_checked():
    assert parse_episode_weight("episode_fix_*=3") == ("episode_fix_*", 3.0)
    assert parse_episode_weight("a=b=0.5") == ("a=b", 0.5)  # the weight follows the last '='
    for bad in ("episode_fix_*", "=3", "episode_fix_*=three", "episode_fix_*=0"):
        with pytest.raises(ConfigError):
            parse_episode_weight(bad)


def test_train_config_keeps_the_weights_as_float_pairs():
    tc = TrainConfig(episode_weights=[["episode_fix_*", 3]])
    assert tc.episode_weights == (("episode_fix_*", 3.0),)
    assert TrainConfig().episode_weights == ()


@pytest.fixture()
def demo_and_fix(episodes_64, tmp_path) -> Path:
    """The two recorded episodes, named as a DAgger round's training folder names them."""
    files = sorted(episodes_64.glob("episode_*.h5"))
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(files[0], data / "episode_demo_000000.h5")
    shutil.copy(files[1], data / "episode_fix_round1_job0_000000.h5")
    return data


def test_the_loader_draws_the_weighted_episodes_windows_in_proportion(demo_and_fix, tmp_path):
    tc = TrainConfig(steps=1, tokenizer_steps=0, episode_weights=(("episode_fix_*", 4.0),))
    run = setup_run(demo_and_fix, tmp_path / "run", resolve_preset("regression"), tc, resume=False)
    loader, dist_sampler = training_loader(run, run.dataset, 0)
    assert dist_sampler is None
    assert isinstance(loader.sampler, torch.utils.data.WeightedRandomSampler)
    episode = np.array([e for e, _ in run.dataset.index])
    n_demo, n_fix = (episode == 0).sum(), (episode == 1).sum()
    draws = np.concatenate([np.fromiter(iter(loader.sampler), dtype=np.int64) for _ in range(200)])
    assert len(draws) == 200 * len(run.dataset)  # an epoch draws as many windows as there are
    expected = 4 * n_fix / (n_demo + 4 * n_fix)
    sd = np.sqrt(expected * (1 - expected) / len(draws))
    assert abs((episode[draws] == 1).mean() - expected) < 5 * sd
    assert run.extra["episode_weights"] == [["episode_fix_*", 4.0]]  # saved with every checkpoint


def test_unweighted_training_shuffles_as_before(demo_and_fix, tmp_path):
    run = setup_run(demo_and_fix, tmp_path / "run", resolve_preset("regression"), TrainConfig(steps=1), False)
    loader, _ = training_loader(run, run.dataset, 0)
    assert isinstance(loader.sampler, torch.utils.data.RandomSampler)
    assert "episode_weights" not in run.extra


def test_a_typo_fails_before_anything_is_trained(demo_and_fix, tmp_path):
    tc = TrainConfig(steps=1, tokenizer_steps=0, episode_weights=(("episode_fx_*", 3.0),))
    with pytest.raises(ConfigError, match="episode_fx_"):
        train(demo_and_fix, tmp_path / "run", "regression", tc, progress=False)
    assert not (tmp_path / "run").exists()


def test_lima_train_refuses_a_malformed_weight_with_a_message(demo_and_fix, tmp_path):
    exe = Path(sys.executable).parent / "lima"
    res = subprocess.run(
        [str(exe), "train", "--data", str(demo_and_fix), "--out", str(tmp_path / "run"), "--steps", "1",
         "--episode-weight", "episode_fix_*=zero"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 2 and "episode_fix_*=zero" in res.stderr
