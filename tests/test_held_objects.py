"""Held objects: positions in the read-out's layout, NaN where the read-out's own placing stands, the
held objects' offsets following the wrist; and a LiMA run's policy acting on them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lima.configuration_lima import preset
from lima.held_objects import HeldObjects, merge_placed, readout_layout, shared_wrists
from lima.policy import load_policy
from lima.trainer import TrainConfig, train
from robots.errors import ConfigError
from robots.layout import RIGHT_ARM
from robots.sim_rig import SimRig
from robots.wrist_positions import WristPositions
from workflows.eval_policies import LimaEvalPolicy


def test_the_wrists_kinematics_are_built_once_per_thread_and_layouts_agree_with_a_fresh_one():
    import threading

    here = shared_wrists()
    assert shared_wrists() is here  # a policy handed positions at every call builds it once
    other = []
    t = threading.Thread(target=lambda: other.append(shared_wrists()))
    t.start()
    t.join()
    assert other[0] is not here  # its MjData is written on every call: never shared across threads
    q = np.zeros(56)
    q[RIGHT_ARM] = [0.3, -1.0, 1.2, -1.5, -1.5, 0.2]
    positions = np.array([0.4, -0.2, 0.0, 0.55, -0.1, 0.0])
    fresh = readout_layout(positions, q, 12, offsets=True, wrists=WristPositions())
    assert np.array_equal(readout_layout(positions, q, 12, offsets=True), fresh)


def test_the_layout_holds_the_held_objects_and_their_offsets_to_the_wrist_of_q():
    held = HeldObjects((1,), object_dims=12, offsets=True)  # two objects, xyz, then offsets
    held.remember(np.array([0.4, -0.2, 0.0, 0.55, -0.1, 0.0, 9, 9, 9, 9, 9, 9]))
    q = np.zeros(56)
    q[RIGHT_ARM] = [0.1, -1.2, 1.5, -1.8, -1.5, 0.0]
    out = held.layout(q)[0]
    wrist = WristPositions().positions(q[None])["right"][0]
    assert np.isnan(out[0:3]).all() and np.isnan(out[6:9]).all()  # the first object: the read-out's
    assert np.allclose(out[3:6], [0.55, -0.1, 0.0])
    assert np.allclose(out[9:12], np.array([0.55, -0.1, 0.0]) - wrist, atol=1e-6)
    q2 = q.copy()
    q2[RIGHT_ARM.start] += 0.2  # the wrist moves; the held object does not
    out2 = held.layout(q2)[0]
    assert np.allclose(out2[3:6], out[3:6]) and not np.allclose(out2[9:12], out[9:12])
    held.reset()
    with pytest.raises(ConfigError, match="no placing remembered"):
        held.layout(q)


def test_bad_holds_and_positions_are_named():
    with pytest.raises(ConfigError, match=r"held objects \[2\] name no object: the read-out places 2"):
        HeldObjects((2,), object_dims=6, offsets=False)
    with pytest.raises(ConfigError, match="need a model with an object read-out"):
        HeldObjects((0,), object_dims=0, offsets=False)
    assert not HeldObjects((), object_dims=0, offsets=False)  # nothing held: allowed anywhere
    with pytest.raises(ConfigError, match=r"reads 2 objects' positions \(6 values\), got 9"):
        readout_layout(np.zeros(9), np.zeros(56), 6, offsets=False)
    read = torch.zeros(1, 6)
    with pytest.raises(ConfigError, match="objects of shape"):
        merge_placed(read, torch.zeros(1, 3), 0.0, 1.0)
    given = torch.tensor([[float("nan"), 1.0, 2.0, float("nan"), 4.0, 5.0]])
    merged = merge_placed(read, given, torch.ones(6), torch.full((6,), 2.0))
    assert torch.equal(merged, torch.tensor([[0.0, 0.0, 0.5, 0.0, 1.5, 2.0]]))  # normalized where given


@pytest.fixture(scope="module")
def lima_run(episodes_64, tmp_path_factory):
    cfg = preset("tiny", image_size=64, patch=2, chunk=8, coarse_steps=4, intent_lag=0, latent_shift=0,
                 refiner_arch="chunk_mlp", chunk_hidden=64, object_aux=1.0, object_offsets=True)  # fmt: skip
    tc = TrainConfig(steps=3, batch_size=2, warmup_steps=1, decay_steps=3, num_workers=0, tokenizer_steps=2)
    return train(episodes_64, tmp_path_factory.mktemp("lima_objects") / "run", cfg, tc, progress=False)


def test_a_lima_policy_acts_on_held_and_handed_positions(lima_run):
    with SimRig(image_size=(64, 64)) as rig:
        rig.reset(seed=5)
        obs = rig.observe(images=True)
        truth = np.concatenate([p[:3] for p in rig.object_poses().values()])
        policy = load_policy(lima_run, asynchronous=False, blend_steps=0)
        try:
            policy.reset("stack the cups", seed=0)
            policy.keep_readout = True
            own = policy.act(obs)
            assert policy.last_readout.shape == (12,)
            policy.reset("stack the cups", seed=0)
            handed = policy.act(obs, objects=truth + 0.05)
            assert not np.allclose(handed, own, atol=1e-6)  # the Refiner acts on what it is given
            policy.hold_objects = (0, 1)  # everything held: the first placing, offsets by kinematics
            policy.reset("stack the cups", seed=0)
            policy.act(obs)
            first = policy.last_readout[:6].copy()
            held_second = policy.act(obs)
            policy.hold_objects = ()  # the same two calls (the same random draws), handed the first placing
            policy.reset("stack the cups", seed=0)
            policy.act(obs, objects=first)
            assert np.allclose(held_second, policy.act(obs, objects=first), atol=1e-6)
        finally:
            policy.close()
        oracle = LimaEvalPolicy(lima_run, asynchronous=False, oracle=rig)
        try:
            assert oracle.name.endswith("(true object positions)")
            oracle.reset(0, "stack the cups")
            oracle.act(obs)
        finally:
            oracle.close()
