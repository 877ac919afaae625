"""lima.policy: consecutive chunks are crossfaded from where the previous chunk is *now*, i.e. advanced
by as many steps as the observations' time stamps say were executed."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lima.configuration_lima import preset
from lima.modeling_lima import LimaModel
from lima.policy import Policy
from lima.processor_lima import LimaProcessor

CAMERAS = ["head", "left_wrist", "right_wrist"]
FPS = 30.0


@pytest.fixture
def policy():
    cfg = preset("tiny", image_size=64, patch=2, chunk=16, coarse_steps=4, intent_lag=8)
    torch.manual_seed(0)
    model = LimaModel(cfg, LimaProcessor(cfg, np.zeros(56), np.ones(56))).eval()
    state = {"cameras": CAMERAS, "state_mean": np.zeros(56).tolist(), "state_std": np.ones(56).tolist(),
             "fps": FPS}  # fmt: skip
    p = Policy(model, state, "stack", blend_steps=4)
    yield p
    p.close()


def _ramp(start: int, k: int = 16) -> np.ndarray:
    """A chunk whose step i targets (start + i) * 0.01 rad on every joint: a steady motion."""
    return np.repeat(((start + np.arange(k)) * 0.01)[:, None], 56, axis=1)


def _act(policy: Policy, monkeypatch, chunk: np.ndarray, sim_time: float | None) -> np.ndarray:
    monkeypatch.setattr(policy.runtime, "step", lambda obs: torch.from_numpy(chunk))
    images = {c: np.zeros((64, 64, 3), np.uint8) for c in CAMERAS}
    return policy.act(SimpleNamespace(images=images, q=np.zeros(56), sim_time=sim_time))


def test_a_consistent_new_chunk_passes_unchanged_after_eight_executed_steps(policy, monkeypatch):
    _act(policy, monkeypatch, _ramp(0), 0.0)
    out = _act(policy, monkeypatch, _ramp(8), 8 / FPS)  # 8 steps later the motion is at step 8
    np.testing.assert_allclose(out, _ramp(8), atol=1e-12)  # nothing pulled back to step 1's target


def test_a_disagreeing_chunk_fades_in_from_the_previous_chunks_present_target(policy, monkeypatch):
    _act(policy, monkeypatch, _ramp(0), 0.0)
    new = _ramp(8) + 0.5  # the new chunk wants to be 0.5 rad elsewhere
    out = _act(policy, monkeypatch, new, 8 / FPS)
    w = np.array([0.2, 0.4, 0.6, 0.8])[:, None]  # the new chunk's weights over the 4 blended steps
    np.testing.assert_allclose(out[:4], (1 - w) * _ramp(0)[8:12] + w * new[:4], atol=1e-12)
    np.testing.assert_allclose(out[4:], new[4:], atol=1e-12)
    assert policy.blend_skipped == 0


def test_without_time_stamps_the_new_chunk_is_taken_and_the_skip_counted(policy, monkeypatch):
    _act(policy, monkeypatch, _ramp(0), None)
    new = _ramp(8) + 0.5
    np.testing.assert_array_equal(_act(policy, monkeypatch, new, None), new)
    assert policy.blend_skipped == 1
    policy.reset("stack")
    assert policy.blend_skipped == 0


def test_a_previous_chunk_that_has_run_out_is_not_blended(policy, monkeypatch):
    _act(policy, monkeypatch, _ramp(0), 0.0)
    new = _ramp(20) + 0.5
    np.testing.assert_array_equal(_act(policy, monkeypatch, new, 16 / FPS), new)  # all 16 executed
