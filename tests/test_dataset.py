"""The training-side reader: windows, padding, statistics, and clear errors on bad data."""

from __future__ import annotations

import numpy as np
import pytest
from episode_fakes import META, fake_obs

from recorder.dataset import EpisodeDataset, WindowConfig
from recorder.episode_file import load_episode
from recorder.episode_writer import EpisodeWriter, RecorderConfig
from recorder.errors import EpisodeFormatError


def _write(directory, n: int, start: int = 0) -> None:
    w = EpisodeWriter(directory, META, RecorderConfig(flush_interval_s=0.1))
    for k in range(start, start + n):
        o = fake_obs(k, 48)
        w.add_frame(o, np.full(56, k + 0.5), t_ns=o.t_ns)
    w.finish()


def test_windows_chunks_padding_and_future_views(tmp_path):
    _write(tmp_path, 40)
    _write(tmp_path, 36, start=100)
    ds = EpisodeDataset(tmp_path, WindowConfig(chunk=8, future_offsets=(4, 16), image_size=32))
    assert len(ds) == 76 and ds.cameras == ("head", "left_wrist", "right_wrist")
    item = ds[3]
    np.testing.assert_array_equal(item["state"], np.full(56, 3.0))
    np.testing.assert_array_equal(item["action"][:, 0], np.arange(3, 11) + 0.5)
    assert not item["action_is_pad"].any()
    assert item["images"]["head"].shape == (32, 32, 3) and item["future_images"]["head"].shape == (
        2,
        32,
        32,
        3,
    )
    assert ds.object_dims == 0 and "objects" not in item  # these frames carry no object poses
    last = ds[39]  # last frame of the first episode: the chunk is padded with its last action
    assert last["action_is_pad"].sum() == 7
    np.testing.assert_array_equal(last["action"][:, 0], np.full(8, 39.5))
    second = ds[40]
    assert second["episode"] == 1 and second["state"][0] == 100.0
    # future views are the recorded frames t + offset (clamped)
    ep = load_episode(ds.paths[0])
    ds_full = EpisodeDataset(tmp_path, WindowConfig(chunk=8, future_offsets=(4,)))
    np.testing.assert_array_equal(ds_full[10]["future_images"]["head"][0], ep["images"]["head"][14])
    np.testing.assert_array_equal(ds_full[38]["future_images"]["head"][0], ep["images"]["head"][39])
    all_actions = np.concatenate([np.arange(40) + 0.5, np.arange(100, 136) + 0.5])
    assert ds.action_stats.mean[0] == pytest.approx(all_actions.mean())
    x = np.random.default_rng(0).normal(size=56)
    np.testing.assert_allclose(ds.state_stats.unnormalize(ds.state_stats.normalize(x)), x)


def test_bad_data_fails_before_training(tmp_path):
    with pytest.raises(EpisodeFormatError, match="no finished episodes"):
        EpisodeDataset(tmp_path)
    _write(tmp_path, 5)
    with pytest.raises(EpisodeFormatError, match="shorter than one action chunk"):
        EpisodeDataset(tmp_path, WindowConfig(chunk=32))
    with pytest.raises(EpisodeFormatError, match=r"missing camera streams \['belly'\]"):
        EpisodeDataset(tmp_path, WindowConfig(chunk=4, cameras=("head", "belly")))
    with pytest.raises(ValueError, match="chunk"):
        WindowConfig(chunk=0)
