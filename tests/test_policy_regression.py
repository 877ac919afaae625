"""``RegressionPolicy`` with objects handed in: the positions the head acts on come from its read-out, or
from elsewhere (the simulator's truth, through ``RegressionEvalPolicy(run, oracle=rig)``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from lima.configuration_regression import RegressionConfig
from lima.policy import load_policy
from lima.trainer import TrainConfig, train
from robots.errors import ConfigError
from robots.sim_rig import SimRig
from workflows.eval_policies import RegressionEvalPolicy

TINY = TrainConfig(steps=3, batch_size=2, warmup_steps=1, decay_steps=3, num_workers=0, tokenizer_steps=2)


def _train(episodes: Path, out: Path, **overrides) -> Path:
    cfg = RegressionConfig(image_size=64, chunk=8, hidden=64, **overrides)
    return train(episodes, out, cfg, TINY, progress=False)


@pytest.fixture(scope="module")
def runs(episodes_64, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("regression_runs")
    return {
        # the views reach the MLP only through the read-out, offsets to the right wrist beside it
        "objects": _train(
            episodes_64, root / "objects", object_aux=1.0, objects_only=True, object_offsets=True
        ),
        "positions": _train(episodes_64, root / "positions", object_aux=1.0, objects_only=True),
        "plain": _train(episodes_64, root / "plain"),
    }


@pytest.fixture(scope="module")
def rig():
    with SimRig(image_size=(64, 64)) as r:
        r.reset(seed=5)
        yield r


def test_the_read_out_positions_handed_back_give_the_same_chunk_and_others_a_different_one(runs, rig):
    obs = rig.observe(images=True)
    truth = np.concatenate([p[:3] for p in rig.object_poses().values()])
    policy = load_policy(runs["positions"])
    try:
        policy.keep_readout = True
        own = policy.act(obs)
        read = policy.last_readout
        assert read.shape == (6,)  # two cups, xyz each
        assert np.abs(policy.act(obs, objects=read) - own).max() < 1e-5
        assert np.abs(policy.act(obs, objects=truth + 0.05) - own).max() > 1e-5  # it acts on what it is given
    finally:
        policy.close()
    offsets = load_policy(runs["objects"])
    try:
        offsets.keep_readout = True
        own = offsets.act(obs)
        assert offsets.last_readout.shape == (12,)  # and their offsets to the right wrist
        # given positions, the offsets come from the kinematics of q
        assert np.abs(offsets.act(obs, objects=truth + 0.05) - own).max() > 1e-5
    finally:
        offsets.close()


def test_positions_of_the_wrong_size_or_for_a_head_without_a_read_out_are_refused(runs, rig):
    obs = rig.observe(images=True)
    policy = load_policy(runs["objects"])
    try:
        with pytest.raises(ConfigError, match=r"reads 2 objects' positions \(6 values\), got 3"):
            policy.act(obs, objects=np.zeros(3))
    finally:
        policy.close()
    plain = load_policy(runs["plain"])
    try:
        with pytest.raises(ConfigError, match="no object read-out"):
            plain.act(obs, objects=np.zeros(6))
    finally:
        plain.close()
    with pytest.raises(ConfigError, match="replace an object read-out"):
        RegressionEvalPolicy(runs["plain"], oracle=rig)


def test_the_oracle_evaluation_policy_acts_on_the_rigs_true_positions(runs, rig):
    oracle = RegressionEvalPolicy(runs["objects"], oracle=rig)
    own = RegressionEvalPolicy(runs["objects"])
    try:
        assert oracle.name.endswith("(true object positions)")
        obs = rig.observe(images=True)
        truth = np.concatenate([p[:3] for p in rig.object_poses().values()])
        want = own.policy.act(obs, objects=truth)
        assert np.array_equal(oracle.act(obs), want)
    finally:
        oracle.close()
        own.close()


def test_a_head_that_sees_the_views_only_through_its_read_out_needs_no_images_when_handed_every_object(
    runs, rig
):
    rendered = rig.observe(images=True)
    blind = rig.observe(images=False)
    assert blind.images == {}
    truth = np.concatenate([p[:3] for p in rig.object_poses().values()])
    policy = load_policy(runs["objects"])
    try:
        assert policy.blind_with_objects
        want = policy.act(rendered, objects=truth)
        assert np.array_equal(policy.act(blind, objects=truth), want)  # the same chunk, bit for bit
        with pytest.raises(ConfigError, match="lacks camera images"):  # its own read-out needs them
            policy.act(blind)
        partial = truth.copy()
        partial[:3] = np.nan  # the first cup left to the read-out
        with pytest.raises(ConfigError, match="lacks camera images"):
            policy.act(blind, objects=partial)
        with pytest.raises(ConfigError, match="handed every object's position"):
            policy.model.predict(None, torch.zeros(1, 56), objects=torch.full((1, 12), float("nan")))
        policy.keep_readout = True  # the read-out kept for diagnostics is read from the views
        assert not policy.blind_with_objects
    finally:
        policy.close()
    oracle, own = RegressionEvalPolicy(runs["objects"], oracle=rig), RegressionEvalPolicy(runs["objects"])
    try:
        assert not oracle.needs_images and own.needs_images
        assert np.array_equal(oracle.act(blind), want)
    finally:
        oracle.close()
        own.close()
    held = RegressionEvalPolicy(runs["positions"], hold=(1,))
    try:
        assert held.needs_images  # held objects come from a read-out of the views
    finally:
        held.close()


def test_held_objects_stay_where_the_trials_first_read_out_placed_them(runs, rig):
    policy = load_policy(runs["objects"])
    try:
        policy.reset("stack the cups", seed=0)
        policy.keep_readout, policy.hold_objects = True, (0, 1)
        policy.act(rig.observe(images=True))
        first = policy.last_readout[:6].copy()
        blue = rig.object_poses()["cup_blue"]
        rig.task.place(rig.data, "cup_blue", blue[:3] + [0.03, 0.03, 0.0], blue[3:])
        rig.set_joint_positions(rig.measured_joints())  # mj_forward: the moved cup is in the views
        later = rig.observe(images=True)
        held = policy.act(later)
        assert not np.allclose(policy.last_readout[:6], first)  # the read-out saw the move...
        assert np.array_equal(held, policy.act(later, objects=first))  # ...the head acts on the first
        policy.reset("stack the cups", seed=0)  # a new trial places them afresh
        fresh = policy.act(later)
        assert np.array_equal(fresh, policy.act(later, objects=policy.last_readout[:6]))
        with pytest.raises(ConfigError, match=r"held objects \[2\] name no object: the read-out places 2"):
            policy.hold_objects = (2,)
    finally:
        policy.close()


def _head(**overrides):
    from lima.modeling_regression import LatentRegressionModel

    cfg = RegressionConfig(
        image_size=64, chunk=4, hidden=32, conv_width=8, object_aux=1.0, objects_only=True, object_dims=6,
        velocity_input=False, **overrides,
    )  # fmt: skip
    return LatentRegressionModel(cfg, np.zeros(56), np.full(56, 0.1))


def _batch(b: int = 4) -> dict:
    import torch

    g = torch.Generator().manual_seed(0)
    return {
        "latents": {cam: torch.randn(b, 16, 8, 8, generator=g) for cam in ("head", "left", "right")},
        "state": torch.randn(b, 56, generator=g),
        "action": torch.randn(b, 4, 56, generator=g),
        "objects": torch.randn(b, 6, generator=g) * 0.1,
    }


def test_teacher_forcing_trains_the_read_out_on_its_own_loss_and_the_mlp_on_the_recorded_positions():
    import torch

    batch = _batch()
    forced, own = _head(object_teacher=0.003), _head()
    own.load_state_dict(forced.state_dict())
    for model in (forced, own):
        model.train()
        model.zero_grad()
        model.losses(batch, torch.Generator().manual_seed(1))["loss"].backward()
        total = model.object_readout.weight.grad.clone()
        model.zero_grad()  # the gradient of the read-out's own loss alone
        read = model._condition(batch["latents"], batch["state"])[1]
        target = (batch["objects"] - model.object_mean) / model.object_std
        torch.nn.functional.l1_loss(read, target).backward()
        model.own_grad = total, model.object_readout.weight.grad.clone()
    assert torch.allclose(*forced.own_grad, atol=1e-7)  # the action loss does not reach the read-out
    assert not torch.allclose(*own.own_grad, atol=1e-7)  # without teacher forcing it does
    # the MLP is fed the recorded positions: other recorded positions (the same views) change the action
    # loss under teacher forcing, and without it they only reach the read-out's own loss
    moved = dict(batch, objects=batch["objects"] + 1.0)
    for model, changes in ((forced, True), (own, False)):
        a, b = (model.losses(x, torch.Generator().manual_seed(1))["refine"] for x in (batch, moved))
        assert (not torch.equal(a, b)) is changes  # exact: without it the action loss never sees them
    with pytest.raises(ConfigError, match="object_teacher"):
        RegressionConfig(object_teacher=0.003)  # no read-out to teach
    with pytest.raises(ConfigError, match="object_teacher"):
        _head(object_teacher=-1.0)
