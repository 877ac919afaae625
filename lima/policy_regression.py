"""``RegressionPolicy``: a trained regression-baseline run behind the same ``reset / act / close`` as
:class:`~lima.policy.Policy`, so the evaluator, ``lima check`` and the dashboard run it alike.

``act`` encodes the views with the run's frozen tokenizer, predicts one chunk (a single forward pass, or
with flow matching one sample drawn from the generator ``reset`` seeds; no runtime) and returns (K, 56)
absolute joint targets: the predicted deltas added to the measured q.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from lima.observation import encode_observation, saved_velocity_stats

__all__ = ["RegressionPolicy"]


class RegressionPolicy:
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

    def reset(self, instruction: str | None = None, seed: int = 0) -> None:
        if instruction is not None:
            self.instruction = instruction
        self.inference_s = []
        self.generator = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def act(self, observation) -> np.ndarray:
        t0 = time.perf_counter()
        obs = encode_observation(self, observation)
        chunk = self.model.predict(obs["views"], obs["state"], self.generator, obs.get("velocity"))
        chunk = self.model.processor.unnormalize(chunk)[0]  # (K, 56)
        if self.config.relative_actions:
            chunk = chunk + obs["q"]
        self.inference_s.append(time.perf_counter() - t0)
        return chunk.numpy().astype(np.float64)

    def close(self) -> None:
        pass
