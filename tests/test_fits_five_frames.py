"""A run trained on five frames fits them: ``lima train`` end to end (tokenizer pretraining, frozen
latents, normalization, relative chunks, checkpoint) and then the run's policy on those frames, for LiMA's
tiny recipe and for the regression baseline. A model or a pipeline that cannot overfit five frames cannot
learn a task, whatever else it does, so this fails CI."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
import torch

from lima.configuration_lima import LimaConfig, preset
from lima.configuration_regression import RegressionConfig
from lima.object_targets import readout_targets
from lima.observation import encode_observation
from lima.policy import load_policy
from lima.trainer import TrainConfig, train
from recorder import schema
from recorder.dataset import EpisodeDataset, WindowConfig
from robots.wrist_positions import WristPositions


@pytest.fixture(scope="module")
def five_frames(episodes_64, tmp_path_factory):
    """One recorded episode whose labels start five frames before its end: five training items."""
    out = tmp_path_factory.mktemp("five")
    src = sorted(episodes_64.glob("episode_*.h5"))[-1]  # the one whose arm moves more near its end
    dst = out / src.name
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        n = f["frames/t_ns"].shape[0]
        f.attrs[schema.LABELS_FROM_FRAME] = n - 14  # the arm still moves there (the expert's reach)
    return out


# the tiny recipe at 64 px; without the random shifts, which exist to keep a model from fitting its
# frames exactly
TINY_64 = {"image_size": 64, "patch": 2, "chunk": 8, "coarse_steps": 4, "intent_lag": 0, "latent_shift": 0}
# LiMA with the convolution + MLP Refiner (refiner_arch="chunk_mlp") in place of the DiT
CHUNK_MLP_64 = TINY_64 | {"refiner_arch": "chunk_mlp", "chunk_hidden": 256}
CONFIGS = {
    "lima_tiny": preset("tiny", **TINY_64),
    "lima_tiny_chunk_mlp": preset("tiny", **CHUNK_MLP_64),
    # and with an object read-out (offsets to the right wrist too) feeding its MLP
    "lima_tiny_chunk_mlp_objects": preset("tiny", **CHUNK_MLP_64, object_aux=1.0, object_offsets=True),
    "regression": RegressionConfig(image_size=64, chunk=8, hidden=256, latent_shift=0),
    "regression_keypoints": RegressionConfig(
        image_size=64, chunk=8, hidden=256, latent_shift=0, view_features="keypoints", conv_width=32
    ),
    "regression_objects": RegressionConfig(
        image_size=64, chunk=8, hidden=256, latent_shift=0, object_aux=1.0
    ),
    # a sampled chunk: one draw from the learned flow must land on each frame's recorded chunk
    "regression_flow": RegressionConfig(
        image_size=64, chunk=8, hidden=256, latent_shift=0, objective="flow_matching"
    ),
    # with the measured joint velocities beside the state (velocity_input)
    "regression_velocity": RegressionConfig(
        image_size=64, chunk=8, hidden=256, latent_shift=0, velocity_input=True
    ),
    "regression_objects_only": RegressionConfig(
        image_size=64, chunk=8, hidden=256, latent_shift=0, object_aux=1.0, objects_only=True
    ),
    # the views only through a read-out that also places the cups relative to the right wrist
    "regression_objects_offsets": RegressionConfig(
        image_size=64,
        chunk=8,
        hidden=256,
        latent_shift=0,
        object_aux=1.0,
        objects_only=True,
        object_offsets=True,
        velocity_input=True,
    ),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_a_run_trained_on_five_frames_fits_them(five_frames, tmp_path, name):
    torch.manual_seed(0)
    cfg = CONFIGS[name]
    window = WindowConfig(chunk=cfg.chunk, future_offsets=(cfg.chunk,), image_size=cfg.image_size)
    ds = EpisodeDataset(five_frames, window)
    items = [ds[i] for i in range(len(ds))][-5:]
    tc = TrainConfig(steps=500, batch_size=5, warmup_steps=20, decay_steps=500, tokenizer_steps=40,
                     num_workers=0, checkpoint_every=500, ema_decay=0.9)  # fmt: skip
    run = train(five_frames, tmp_path / name, cfg, tc, progress=False)
    policy = load_policy(run)
    errors, holds = [], []
    try:
        for it in items:
            policy.reset(it["instruction"], seed=0)
            chunk = policy.act({"images": it["images"], "q": it["state"], "qd": it["velocity"]})
            real = ~np.asarray(it["action_is_pad"])
            recorded, state = np.asarray(it["action"])[real], np.asarray(it["state"])
            moving = np.abs(recorded - state[None]).max(axis=0) > 1e-3  # the joints the chunk moves
            errors.append(np.abs(chunk[real][:, moving] - recorded[:, moving]).mean())
            holds.append(np.abs(state[None, moving] - recorded[:, moving]).mean())
    finally:
        policy.close()
        ds.close()
    err, hold = float(np.mean(errors)), float(np.mean(holds))
    # the recorded chunks, to a fifth of what holding still misses them by
    assert err < 0.2 * hold, (name, err, hold)
    if isinstance(cfg, LimaConfig) and cfg.object_aux:  # the Refiner's read-out learned the objects
        history = json.loads((run / "history.json").read_text())
        assert policy.model.config.object_dims == 12
        assert history[-1]["objects"] < 0.2 * history[0]["objects"], (history[0], history[-1])
    if isinstance(cfg, RegressionConfig) and cfg.object_aux:  # the read-out places the objects there
        offsets = cfg.object_offsets
        # two cups, xyz each, and with offsets each relative to the right wrist
        assert policy.model.config.object_dims == (12 if offsets else 6)
        wrists = WristPositions() if offsets else None
        with torch.no_grad():
            for it in items:
                obs = encode_observation(policy, {"images": it["images"], "q": it["state"],
                                                  "qd": it["velocity"]})  # fmt: skip
                got = policy.model.predict_objects(obs["views"], obs["state"], obs.get("velocity"))
                want = readout_targets(it["objects"][None], it["state"][None], wrists)[0]
                assert np.abs(got[0].numpy() - want).max() < 0.01, (got, want)
        # and the command that reports it: the two cups, to well under a centimetre on these frames
        from workflows.object_readout import readout_errors_cm

        errors = readout_errors_cm(run, five_frames, samples=5)
        names = ["cup_blue", "cup_red"] + (["cup_blue-wrist", "cup_red-wrist"] if offsets else [])
        assert sorted(errors) == sorted(f"{n}.{k}" for n in names for k in "xy")
        assert max(errors.values()) < 1.0, errors


def test_lima_eval_rolls_out_a_regression_run(five_frames, tmp_path):
    """``lima eval --policy RUN`` knows a regression run by its config and rolls it out."""
    from workflows.eval_policies import choose_policy
    from workflows.evaluate import EvalConfig, evaluate

    cfg = RegressionConfig(image_size=64, chunk=8, hidden=64)
    tc = TrainConfig(steps=3, batch_size=5, warmup_steps=1, decay_steps=3, tokenizer_steps=2, num_workers=0)
    run = train(five_frames, tmp_path / "reg", cfg, tc, progress=False)
    choice = choose_policy(str(run), "stack_cup")
    assert choice.image_size == 64
    with pytest.raises(ValueError, match="LiMA runs only"):
        choose_policy(str(run), "stack_cup", sampling_noise=0.0)
    report = evaluate(choice.make, tmp_path / "eval", EvalConfig(trials=1, max_seconds=0.6, image_size=64,
                                                                  video_trials=0))  # fmt: skip
    assert report.policy.startswith("regression:") and report.trials[0].steps == 18
    assert report.inference_time_s() > 0


def test_a_head_without_the_state_input_reads_only_the_views():
    """``state_input = False``: the chunk depends on the views alone (the copycat shortcut through the
    current pose is closed), and still on the views."""
    from lima.modeling_regression import LatentRegressionModel

    torch.manual_seed(0)
    cfg = RegressionConfig(image_size=64, chunk=4, hidden=32, conv_width=8, state_width=8, state_input=False)
    std = np.full(56, 0.1)
    model = LatentRegressionModel(cfg, np.zeros(56), std).eval()
    views = {c: torch.randn(2, 16, 8, 8) for c in ("head", "left_wrist", "right_wrist")}
    a = model.predict(views, torch.randn(2, 56))
    b = model.predict(views, torch.randn(2, 56))
    torch.testing.assert_close(a, b)
    other = {c: v + 1.0 for c, v in views.items()}
    assert not torch.allclose(model.predict(other, torch.randn(2, 56)), a)


def test_a_head_with_the_velocity_input_reads_it_and_refuses_to_go_without():
    """``velocity_input``: the chunk depends on the velocities given beside the state, and a call
    without them is refused rather than run on a zero that means "at rest"."""
    from lima.modeling_regression import LatentRegressionModel
    from robots.errors import ConfigError

    torch.manual_seed(0)
    cfg = RegressionConfig(
        image_size=64, chunk=4, hidden=32, conv_width=8, state_width=8, velocity_input=True
    )
    model = LatentRegressionModel(cfg, np.zeros(56), np.full(56, 0.1)).eval()
    views = {c: torch.randn(2, 16, 8, 8) for c in ("head", "left_wrist", "right_wrist")}
    state, qd = torch.randn(2, 56), torch.randn(2, 56)
    a = model.predict(views, state, velocity=qd)
    assert not torch.allclose(model.predict(views, state, velocity=qd + 1.0), a)
    with pytest.raises(ConfigError, match="velocities"):
        model.predict(views, state)
    with pytest.raises(ConfigError, match="state_input"):
        RegressionConfig(velocity_input=True, state_input=False)


def test_a_velocity_policy_needs_qd_in_its_observation(five_frames, tmp_path):
    """The rolled-out policy takes ``qd`` from the observation, normalized by the run's saved std."""
    from robots.errors import ConfigError

    cfg = RegressionConfig(image_size=64, chunk=8, hidden=64, velocity_input=True)
    tc = TrainConfig(steps=3, batch_size=5, warmup_steps=1, decay_steps=3, tokenizer_steps=2, num_workers=0)
    run = train(five_frames, tmp_path / "vel", cfg, tc, progress=False)
    policy = load_policy(run)
    ds = EpisodeDataset(five_frames, WindowConfig(chunk=8, future_offsets=(8,), image_size=64))
    try:
        it = ds[len(ds) - 1]
        assert policy.velocity_stats is not None and policy.velocity_stats.std.shape == (56,)
        with pytest.raises(ConfigError, match="qd"):
            policy.act({"images": it["images"], "q": it["state"]})
        obs = encode_observation(policy, {"images": it["images"], "q": it["state"], "qd": it["velocity"]})
        np.testing.assert_allclose(
            obs["velocity"][0].numpy(),
            np.clip(it["velocity"] / policy.velocity_stats.std, -5.0, 5.0),
            rtol=1e-5, atol=1e-6,
        )  # fmt: skip
    finally:
        policy.close()
        ds.close()


def test_objects_only_needs_the_read_out_it_routes_the_views_through():
    from robots.errors import ConfigError

    with pytest.raises(ConfigError, match="objects_only"):
        RegressionConfig(objects_only=True)


def test_wrist_offsets_and_a_lima_read_out_need_what_they_build_on():
    from robots.errors import ConfigError

    with pytest.raises(ConfigError, match="object_offsets"):
        RegressionConfig(object_offsets=True)
    with pytest.raises(ConfigError, match="object_offsets"):
        preset("tiny", refiner_arch="chunk_mlp", object_offsets=True)
    with pytest.raises(ConfigError, match="chunk_mlp"):  # the DiT Refiner has no read-out
        preset("tiny", object_aux=1.0)
