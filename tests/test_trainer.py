"""lima train: schedule, checkpoints round trip, resume, determinism, torchrun DDP on CPU, the Policy."""

from __future__ import annotations

import dataclasses
import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from lima.configuration_lima import preset
from lima.policy import Policy
from lima.trainer import TrainConfig, load_model, lr_at, train

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def episodes(episodes_128):
    return episodes_128


def test_paper_learning_rate_schedule():
    tc = TrainConfig(peak_lr=1e-4, steps=50_000)  # a run as long as the paper's: its 2.5K and 40K
    assert (tc.warmup_steps, tc.decay_steps) == (2500, 40_000)
    assert lr_at(0, tc) == pytest.approx(1e-4 / 2500)
    assert lr_at(2499, tc) == pytest.approx(1e-4)
    assert lr_at(40_000, tc) == pytest.approx(0.06e-4)
    assert lr_at(39_999, tc) == pytest.approx(0.3e-4, rel=1e-3)
    with pytest.raises(ValueError, match="steps"):
        TrainConfig(steps=0)
    with pytest.raises(ValueError, match="peak_lr"):
        lr_at(0, TrainConfig())  # unresolved: train() takes it from the preset


def test_the_schedule_follows_the_step_count_unless_given():
    """A Python caller's default run is the one `lima train` makes from the same numbers: a 2000-step
    run warms up over 100 steps (5%) and decays over its 2000, not over the paper's 2.5K and 40K."""
    tc = TrainConfig(steps=2000, peak_lr=1e-3)
    assert (tc.warmup_steps, tc.decay_steps) == (100, 2000)
    assert lr_at(99, tc) == pytest.approx(1e-3)
    assert lr_at(1999, tc) == pytest.approx(0.3e-3, rel=2e-3)  # the decay ends at the last step
    assert (TrainConfig(steps=10, warmup_steps=4).warmup_steps, TrainConfig(steps=10).decay_steps) == (4, 10)
    with pytest.raises(ValueError, match="warmup_steps"):
        TrainConfig(warmup_steps=0)


def test_budget_schedule_anneals_over_the_wall_clock():
    tc = TrainConfig(peak_lr=1e-3, warmup_steps=100, max_minutes=10.0, schedule="budget")
    assert lr_at(0, tc, 0.0) == pytest.approx(1e-5)  # the warm-up is still counted in steps
    assert lr_at(100, tc, 0.0) == pytest.approx(1e-3)
    assert lr_at(5000, tc, 0.5) == pytest.approx(1e-3 * (0.06 + 0.47))
    assert lr_at(5000, tc, 1.0) == pytest.approx(0.06e-3) == lr_at(9000, tc, 1.7)  # past the deadline
    with pytest.raises(ValueError, match="fraction of the wall-clock budget"):
        lr_at(5000, tc)
    with pytest.raises(ValueError, match="set max_minutes"):
        TrainConfig(schedule="budget")
    with pytest.raises(ValueError, match="'paper' or 'budget'"):
        TrainConfig(schedule="cosine")


def test_learning_rate_comes_from_the_preset(episodes, tmp_path):
    assert preset("tiny").optimizer_lr == 1e-3 and preset("paper").optimizer_lr == 1e-4
    with pytest.raises(ValueError, match="optimizer_lr"):
        preset("tiny", optimizer_lr=0.0)
    tc = dataclasses.replace(_tc(2), peak_lr=None)
    run = train(episodes, tmp_path / "r", preset("tiny", optimizer_lr=3e-3), tc, progress=False)
    history = json.loads((run / "history.json").read_text())
    assert history[-1]["step"] == 2 and history[-1]["lr"] == pytest.approx(3e-3)  # end of warm-up


def _tc(steps: int) -> TrainConfig:
    return TrainConfig(
        steps=steps, batch_size=2, warmup_steps=2, decay_steps=steps, num_workers=0, log_every=2,
        checkpoint_every=100, peak_lr=1e-3, tokenizer_steps=2,
    )  # fmt: skip


def test_train_checkpoint_resume_and_determinism(episodes, tmp_path):
    run = train(episodes, tmp_path / "a", "tiny", _tc(6), progress=False)
    ckpt = run / "checkpoints" / "last"
    assert (ckpt / "model.safetensors").is_file() and (run / "loss_curves.png").is_file()
    assert any((run / "tensorboard").iterdir())
    model, state = load_model(run, use_ema=False)
    saved = load_file(str(ckpt / "model.safetensors"))
    for k, v in model.state_dict().items():
        assert torch.equal(v, saved[k]), k
    assert state["step"] == 6 and len(state["action_mean"]) == 56
    # same seed, same data: the same losses
    run_b = train(episodes, tmp_path / "b", "tiny", _tc(6), progress=False)
    ha = json.loads((run / "history.json").read_text())
    hb = json.loads((run_b / "history.json").read_text())
    assert [h["loss"] for h in ha] == [h["loss"] for h in hb]
    # resume continues where it stopped
    train(episodes, tmp_path / "a", "tiny", _tc(10), resume=True, progress=False)
    assert json.loads((ckpt / "state.json").read_text())["step"] == 10
    assert [h["step"] for h in json.loads((run / "history.json").read_text())] == [2, 4, 6, 8, 10]


def test_policy_acts_with_smooth_chunk_boundaries(episodes, tmp_path):
    from robots.sim_rig import SimRig

    run = train(episodes, tmp_path / "p", "tiny", _tc(4), progress=False)
    policy = Policy.load(run, instruction="stack the cups")
    with SimRig(image_size=(96, 96)) as rig:
        obs = rig.reset(0)
        chunks = [policy.act(obs) for _ in range(6)]
    policy.close()
    for c in chunks:
        assert c.shape == (preset("tiny").chunk, 56) and np.all(np.isfinite(c))
    assert policy.runtime.stats.dreamer_started_at == [0, 4] and policy.runtime.stats.refiner_calls == 6
    with pytest.raises(ValueError, match="lacks camera images"):
        policy.act({"images": {}, "q": np.zeros(56)})


def test_a_run_trained_on_relative_chunks_acts_in_absolute_targets(episodes, tmp_path):
    """The chunk comes back as absolute targets: the measured q is added to the de-normalized chunk.
    The left arm never moves in the recorded Stack Cup episodes, so its targets are the measured pose."""
    from robots.layout import LEFT_ARM
    from robots.sim_rig import SimRig

    cfg = preset("tiny", relative_actions=True)
    run = train(episodes, tmp_path / "r", cfg, _tc(2), progress=False)
    policy = Policy.load(run)
    assert policy.config.relative_actions
    with SimRig(image_size=(128, 128)) as rig:
        obs = rig.reset(0)
        chunk = policy.act(obs)
    policy.close()
    assert chunk.shape == (cfg.chunk, 56) and np.all(np.isfinite(chunk))
    held = np.broadcast_to(obs.q[LEFT_ARM], (cfg.chunk, 6))
    np.testing.assert_allclose(chunk[:, LEFT_ARM], held, atol=1e-4)
    again = Policy.load(run)
    with pytest.raises(ValueError, match="q must be"):
        again.act({"images": obs.images, "q": np.zeros(12)})
    again.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_torchrun_two_processes_on_cpu(episodes, tmp_path):
    out = tmp_path / "ddp"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
        "--master_port", str(_free_port()), "-m", "workflows.lima_cli", "train", "--data", str(episodes),
        "--out", str(out), "--steps", "3", "--batch-size", "2", "--workers", "0", "--tokenizer-steps", "2",
    ]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((out / "checkpoints" / "last" / "state.json").read_text())["step"] == 3


def test_a_wall_clock_budget_stops_training_and_logs_the_last_step(episodes, tmp_path):
    tc = TrainConfig(steps=100_000, batch_size=2, warmup_steps=1, decay_steps=10, num_workers=0,
                     log_every=1000, max_minutes=0.002, tokenizer_steps=2)  # fmt: skip
    run = train(episodes, tmp_path / "budget", "tiny", tc, progress=False)
    hist = json.loads((run / "history.json").read_text())
    state = json.loads((run / "checkpoints" / "last" / "state.json").read_text())
    assert 1 <= state["step"] < 100_000 and hist[-1]["step"] == state["step"]
    with pytest.raises(ValueError, match="max_minutes"):
        TrainConfig(max_minutes=0)
