"""The LeRobot ACT baseline: recorded episodes -> LeRobotDataset -> LeRobot's own trainer -> our evaluator.

ACT is shrunk (transformer dims, one layer each) and trained for one step so the whole chain runs in
well under a minute on a small CPU machine; the checks are about the plumbing (the command LeRobot
accepts, the saved model and processors loading back, observation conversion and de-normalization,
the evaluator's report), not about what one step learns.
"""

from __future__ import annotations

import json
import os
import types

import numpy as np
import pytest

from recorder.episode_file import load_episode
from workflows.lerobot_baseline import (
    LeRobotEvalPolicy,
    pretrained_model_dir,
    train_baseline_from_episodes,
    train_lerobot_policy,
    trained_image_size,
)

TINY_ACT = ("--policy.dim_model=32", "--policy.n_heads=2", "--policy.dim_feedforward=64",
            "--policy.n_encoder_layers=1", "--policy.n_vae_encoder_layers=1",
            "--policy.latent_dim=8")  # fmt: skip


@pytest.fixture(scope="module")
def act_run(episodes_64, tmp_path_factory):
    out = tmp_path_factory.mktemp("lerobot_act") / "run"
    model = train_baseline_from_episodes(
        episodes_64, out, "act", steps=1, batch_size=2, extra_args=TINY_ACT, log=lambda _: None
    )
    return out, model


def test_training_writes_a_loadable_model_and_its_record(act_run):
    out, model = act_run
    assert model == pretrained_model_dir(out) and (model / "policy_preprocessor.json").is_file()
    assert LeRobotEvalPolicy(model).name == "lerobot-act:run"  # named for the run, not its model folder
    record = json.loads((out / "baseline.json").read_text())
    assert record["steps"] == 1 and record["update_s_per_step"] > 0
    assert "--policy.pretrained_backbone_weights=null" in record["command"]
    cfg = json.loads((model / "config.json").read_text())
    assert cfg["type"] == "act" and cfg["chunk_size"] == 32 and cfg["pretrained_backbone_weights"] is None
    assert cfg["dim_model"] == 32  # the extra arguments reached LeRobot's config
    assert trained_image_size(out) == 64


def test_act_output_is_denormalized_into_the_data_range(act_run, episodes_64):
    out, _ = act_run
    policy = LeRobotEvalPolicy(out)
    assert policy.name == "lerobot-act:run" and set(policy.cameras) == {"head", "left_wrist", "right_wrist"}
    eps = [load_episode(p, images=True) for p in sorted(episodes_64.glob("episode_*.h5"))]
    actions = np.concatenate([e["action"] for e in eps])
    lo, hi = actions.min(0), actions.max(0)
    margin = 0.5 * (hi - lo) + 0.05  # rad; a normalized (not de-normalized) output would sit near 0
    ep = eps[0]
    k = len(ep["state"]) // 2
    obs = types.SimpleNamespace(q=ep["state"][k], images={c: ep["images"][c][k] for c in policy.cameras})
    policy.reset(0, "")
    chunk = policy.act(obs)
    assert chunk.shape == (32, 56) and np.isfinite(chunk).all()
    assert np.all(chunk >= lo - margin) and np.all(chunk <= hi + margin)
    # some joints' widened ranges exclude [-1, 1], so the check above tells de-normalized from raw output
    assert np.any((lo - margin > 1.0) | (hi + margin < -1.0))
    # a missing camera is named
    del obs.images["left_wrist"]
    with pytest.raises(ValueError, match="missing \\['left_wrist'\\]"):
        policy.act(obs)


def test_act_on_the_sim_rig_and_through_the_evaluator(act_run, sim_rig, tmp_path):
    from workflows.evaluate import EvalConfig, evaluate

    out, _ = act_run
    policy = LeRobotEvalPolicy(out, camera_names=sim_rig.camera_names)
    policy.reset(3, "stack the cups")
    obs = sim_rig.reset(3)
    obs = sim_rig.observe(images=True)  # 96 px: resized to the trained 64 px
    chunk = policy.act(obs)
    assert chunk.shape == (32, 56) and np.isfinite(chunk).all()
    assert policy.timing()["inference_s"] > 0

    config = EvalConfig(trials=1, max_seconds=1.0, video_trials=0, image_size=64)
    report = evaluate(lambda rig: LeRobotEvalPolicy(out, camera_names=rig.camera_names), tmp_path, config,
                      log=lambda _: None)  # fmt: skip
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["policy"] == "lerobot-act:run" and saved["summary"]["trials"] == 1
    trial = report.trials[0]
    assert trial.steps == 30 and trial.timing["chunks"] == 4  # 30 steps, a new chunk every 8
    assert np.isfinite(saved["summary"]["inference_time_ms"]) and saved["summary"]["inference_time_ms"] > 0


def test_bad_inputs_fail_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="no trained LeRobot model"):
        LeRobotEvalPolicy(tmp_path)
    with pytest.raises(FileNotFoundError, match="not a LeRobotDataset"):
        train_lerobot_policy(tmp_path, tmp_path / "run", steps=1)
    with pytest.raises(ValueError, match="unknown LeRobot policy type"):
        train_lerobot_policy(tmp_path, tmp_path / "run", policy_type="pi0", steps=1)


@pytest.mark.skipif(
    not os.environ.get("LIMA_SLOW_TESTS"), reason="slow (~90 s on 2 cores): set LIMA_SLOW_TESTS=1 to run"
)
def test_diffusion_policy_rolls_out_one_step_at_a_time(episodes_64, sim_rig, tmp_path):
    """Diffusion Policy keeps an observation history, so it runs LeRobot's select_action loop."""
    tiny = ("--policy.down_dims=[32,64]", "--policy.diffusion_step_embed_dim=32",
            "--policy.num_inference_steps=4")  # fmt: skip
    train_baseline_from_episodes(
        episodes_64, tmp_path / "run", "diffusion", steps=1, batch_size=2, extra_args=tiny, log=lambda _: None
    )
    policy = LeRobotEvalPolicy(tmp_path / "run", camera_names=sim_rig.camera_names)
    assert policy.mode == "step" and policy.config.n_obs_steps == 2
    with pytest.raises(ValueError, match="mode 'chunk' is for ACT"):
        LeRobotEvalPolicy(tmp_path / "run", mode="chunk")
    sim_rig.reset(0)
    policy.reset(0, "")
    actions = np.concatenate([policy.act(sim_rig.observe(images=True)) for _ in range(10)])
    assert actions.shape == (10, 56) and np.isfinite(actions).all()
    assert policy.timing()["chunks"] == 2  # a forward at steps 0 and 8 (n_action_steps = 8)
