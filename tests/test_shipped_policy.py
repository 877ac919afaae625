"""``lima export`` and the shipped policy: fp16 weights that load and act as the run they came from."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from safetensors import safe_open

from lima.checkpoint import load_model
from lima.configuration_regression import RegressionConfig
from lima.policy import load_policy
from lima.trainer import TrainConfig, train
from robots.errors import ConfigError
from workflows.shipped_policy import ShippedCard, load_card, shipped_policy

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def run(episodes_64, tmp_path_factory) -> Path:
    cfg = RegressionConfig(image_size=64, chunk=8, hidden=256, object_aux=1.0)
    tc = TrainConfig(steps=3, batch_size=2, warmup_steps=1, decay_steps=3, num_workers=0, log_every=1,
                     tokenizer_steps=2)  # fmt: skip
    return train(episodes_64, tmp_path_factory.mktemp("run") / "run", cfg, tc, progress=False)


def test_an_exported_policy_is_half_the_size_and_acts_as_its_run(run, tmp_path):
    out = tmp_path / "shipped"
    res = subprocess.run(
        [str(BIN / "lima"), "export", "--policy", str(run), "--out", str(out), "--ensemble", "0.01",
         "--recipe", "two episodes", "--measured", "nothing"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    model, _ = load_model(run)
    params = {k for k, _ in model.named_parameters()}
    with safe_open(str(out / "model.safetensors"), "pt") as f:
        dtypes = {k: str(f.get_slice(k).get_dtype()) for k in f.keys()}
    assert {dtypes[k] for k in params} == {"F16"}
    assert dtypes["object_mean"] == "F32" and dtypes["object_std"] == "F32"  # statistics stay exact
    weights = run / "checkpoints" / "last" / "ema.safetensors"
    assert (out / "model.safetensors").stat().st_size < 0.6 * weights.stat().st_size
    assert not (out / "optimizer.pt").exists()
    card = load_card(out)
    assert card == ShippedCard("stack_cup", 1, 0.01, str(run), "two episodes", "nothing")

    shipped, _ = load_model(out)
    for k, v in shipped.state_dict().items():
        ref = model.state_dict()[k]
        assert v.dtype == ref.dtype  # cast back to the model's float32
        assert np.allclose(v.numpy(), ref.numpy(), rtol=1e-3, atol=1e-4), k

    from robots.sim_rig import SimRig

    with SimRig(image_size=(64, 64)) as rig:
        obs = rig.reset(seed=3)
        chunks = []
        for folder in (run, out):
            policy = load_policy(folder)
            policy.reset("stack the cups", seed=3)
            chunks.append(np.asarray(policy.act(obs)))
            policy.close()
    assert chunks[0].shape == (8, 56)
    assert np.abs(chunks[0] - chunks[1]).max() < 1e-2  # rad: fp16 rounding, not another policy


def test_a_card_names_what_is_wrong(tmp_path):
    with pytest.raises(ConfigError, match="not a shipped policy"):
        load_card(tmp_path)
    (tmp_path / "policy.json").write_text(json.dumps({"task": "stack_cup", "execute_step": 1}))
    with pytest.raises(ConfigError, match="unknown keys"):
        load_card(tmp_path)
    with pytest.raises(ConfigError, match="one action a chunk"):
        ShippedCard("stack_cup", 8, 0.01, "run")


def test_the_stack_cup_policy_is_shipped_with_its_card():
    folder = shipped_policy("stack_cup")
    assert folder is not None, "policies/stack_cup is missing"
    card = load_card(folder)
    assert card.task == "stack_cup" and card.recipe and card.measured
    assert (folder / "model.safetensors").stat().st_size < 16 * 2**20  # a few MB, in git
    model, state = load_model(folder)
    assert len(state["cameras"]) == 3 and model.config.image_size == 128
    assert shipped_policy("no_such_task") is None
