"""``RegressionPolicy``: a trained regression-baseline run behind the same ``reset / act / close`` as
:class:`~lima.policy.Policy`, so the evaluator, ``lima check`` and the dashboard run it alike.

``act`` encodes the views with the run's frozen tokenizer, predicts one chunk (a single forward pass, or
with flow matching one sample drawn from the generator ``reset`` seeds; no runtime) and returns (K, 56)
absolute joint targets: the predicted deltas added to the measured q. ``act(observation, objects)``
hands a head with an object read-out the objects' positions from elsewhere (the simulator's, to measure
how much of a policy's error is perception) in place of what its read-out places; with
``keep_readout`` set, ``last_readout`` holds what the read-out placed at the last call.

``hold_objects`` names objects (indices in the recorded order) that stay where they stand until the task
puts something on them: the read-out's first placing of them in a trial is kept for the trial
(:mod:`lima.held_objects`).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from lima.held_objects import ReadoutHolds, readout_layout
from lima.observation import encode_observation, saved_velocity_stats

__all__ = ["RegressionPolicy"]


class RegressionPolicy(ReadoutHolds):
    def __init__(self, model, state: dict, instruction: str | None = None):
        self.model, self.state_info = model, state
        self.config = model.config
        self.cameras = tuple(state["cameras"])
        self.state_mean = np.asarray(state["state_mean"], dtype=np.float32)
        self.state_std = np.asarray(state["state_std"], dtype=np.float32)
        self.velocity_stats = saved_velocity_stats(self.config, state)  # None: no velocity input
        self.instruction = instruction or ""
        self.inference_s: list[float] = []
        self.generator = torch.Generator().manual_seed(0)
        self._init_readout()  # held objects, keep_readout / last_readout

    def reset(self, instruction: str | None = None, seed: int = 0) -> None:
        if instruction is not None:
            self.instruction = instruction
        self.inference_s = []
        self.generator = torch.Generator().manual_seed(seed)
        self.held.reset()

    @torch.no_grad()
    def act(self, observation, objects: np.ndarray | None = None) -> np.ndarray:
        """(K, 56) joint targets. ``objects``: (3 n,) the task objects' positions (metres, world frame,
        in the recorded order) given to the head in place of its read-out's."""
        t0 = time.perf_counter()
        c = self.config
        q = np.asarray(observation.q if hasattr(observation, "q") else observation["q"], np.float32)
        placed, read = None, None
        if objects is not None:
            placed = torch.from_numpy(readout_layout(objects, q, c.object_dims, c.object_offsets))
        blind = self.blind_with_objects and self.model.sees_no_views(placed)
        obs = encode_observation(self, observation, views=not blind)
        if objects is None and self.held:
            if self.held.positions is None:  # the trial's first call: nothing covers the objects yet
                read = self._readout(obs)
                self.held.remember(read)
            placed = torch.from_numpy(self.held.layout(q))
        chunk = self.model.predict(
            obs["views"], obs["state"], self.generator, obs.get("velocity"), objects=placed
        )
        chunk = self.model.processor.unnormalize(chunk)[0]  # (K, 56)
        if self.config.relative_actions:
            chunk = chunk + obs["q"]
        self.inference_s.append(time.perf_counter() - t0)
        if self.keep_readout:  # outside the timing: a diagnostic, not part of the policy
            self.last_readout = (self._readout(obs) if read is None else read).astype(np.float64)
        return chunk.numpy().astype(np.float64)

    @property
    def blind_with_objects(self) -> bool:
        """Whether ``act`` handed every object's position reads no images: the head sees the views only
        through its read-out (``objects_only``) and no read-out is kept for diagnostics."""
        return bool(self.config.objects_only and self.config.object_dims and not self.keep_readout)

    def _readout(self, obs: dict) -> np.ndarray:
        """(object_dims,) what the read-out places from these views, metres."""
        return self.model.predict_objects(obs["views"], obs["state"], obs.get("velocity"))[0].numpy()

    def close(self) -> None:
        pass
