"""A rig observation as a trained run's model takes it: its views encoded by the run's frozen tokenizer,
its state normalized by the run's statistics. Shared by :class:`~lima.policy.Policy` and
:class:`~lima.policy_regression.RegressionPolicy`."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from lima.batching import normalize_velocity
from recorder.dataset import NormStats
from robots.errors import ConfigError

__all__ = ["encode_observation", "observation_time", "saved_velocity_stats"]


def encode_observation(policy, observation, views: bool = True) -> dict:
    """A rig observation (or a dict with ``images``, ``q``) as a policy's model takes it: each of
    ``policy.cameras`` resized to the model's views and encoded by its frozen tokenizer, the state
    normalized, the raw q and the observation's time (seconds, or None). A policy whose
    ``velocity_stats`` is set also gets the measured joint velocities (``qd``), normalized as in training.
    With ``views`` False the images are not read (``"views"`` is None): for a model that is handed
    everything it would read from them."""
    q = observation.q if hasattr(observation, "q") else observation["q"]
    if views:
        views = policy.model.encode(_view_tensors(policy, observation))
    else:
        views = None
    q = np.asarray(q, np.float32)
    if q.shape != (policy.config.action_dim,):
        raise ConfigError(f"observation q must be ({policy.config.action_dim},), got {q.shape}")
    state = torch.from_numpy(((q - policy.state_mean) / policy.state_std)[None])
    out = {"views": views, "state": state, "q": torch.from_numpy(q), "time": observation_time(observation)}
    stats = getattr(policy, "velocity_stats", None)
    if stats is not None:
        qd = observation.qd if hasattr(observation, "qd") else observation.get("qd")
        if qd is None:
            raise ConfigError("this policy takes the joint velocities; the observation has no qd")
        qd = np.asarray(qd, np.float64)
        if qd.shape != q.shape:
            raise ConfigError(f"observation qd must be {q.shape}, got {qd.shape}")
        out["velocity"] = torch.from_numpy(normalize_velocity(stats, qd)[None]).float()
    return out


def _view_tensors(policy, observation) -> dict[str, torch.Tensor]:
    """Each of ``policy.cameras``' images as a (1, 3, S, S) float tensor in [0, 1] at the model's size."""
    images = observation.images if hasattr(observation, "images") else observation["images"]
    missing = [c for c in policy.cameras if c not in images]
    if missing:
        raise ConfigError(f"observation lacks camera images {missing}")
    size = policy.config.image_size
    tensors = {}
    for cam in policy.cameras:
        img = images[cam]
        if img.shape[:2] != (size, size):
            img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        tensors[cam] = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].float() / 255.0
    return tensors


def saved_velocity_stats(config, state: dict) -> NormStats | None:
    """The velocity input's normalization saved with a run (None for a model without that input)."""
    if not getattr(config, "velocity_input", False):
        return None
    if "velocity_std" not in state:
        raise ConfigError("the run takes joint velocities (velocity_input) but saved no velocity_std")
    std = np.asarray(state["velocity_std"], dtype=np.float64)
    return NormStats(np.zeros_like(std), std, np.full_like(std, -np.inf), np.full_like(std, np.inf))


def observation_time(observation) -> float | None:
    """Seconds of an observation: simulated time on the sim rig, the host clock on hardware, None for
    a bare dict (then each intent counts as fresh)."""
    sim = getattr(observation, "sim_time", None)
    if sim is not None:
        return float(sim)
    t_ns = getattr(observation, "t_ns", None)
    return None if t_ns is None else t_ns * 1e-9
