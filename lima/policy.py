"""``Policy``: a trained LiMA run behind ``load / reset / act``, used by the evaluator, the dashboard
and the real rig alike.

``act(observation)`` takes a rig :class:`~robots.rig.Observation` (or a dict with ``images``, ``q``)
and returns the next action chunk, (K, 56) absolute joint targets, de-normalized (a run trained on
relative chunks gets the measured q added back). Calls go through the asynchronous runtime (Dreamer
every ``delta_t`` calls, Refiner every call). Consecutive chunks are blended over ``blend_steps`` so the
commanded trajectory stays continuous at chunk boundaries: the new chunk fades in from where the previous
one would be now, which is as many steps on as the observations' time stamps say were executed.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from lima.batching import intent_offset
from lima.intent_lag import lag_steps
from lima.runtime import AsyncRuntime
from lima.trainer import load_model


class Policy:
    def __init__(
        self,
        model,
        state: dict,
        instruction: str | None = None,
        blend_steps: int = 4,
        sampling_noise: float | None = None,
        asynchronous: bool | None = None,
    ):
        """``sampling_noise`` (the bridge sampler's noise scale, 0 = deterministic) and ``asynchronous``
        (False: the Dreamer on every call) override the run's inference settings; None keeps them."""
        import dataclasses

        self.model, self.state_info = model, state
        if sampling_noise is not None:  # BridgeConfig validates the value
            model.bridge.config = dataclasses.replace(model.bridge.config, sampling_noise=sampling_noise)
        self.config = model.config
        self.asynchronous = self.config.asynchronous if asynchronous is None else asynchronous
        self.cameras = tuple(state["cameras"])
        self.state_mean = np.asarray(state["state_mean"], dtype=np.float32)
        self.state_std = np.asarray(state["state_std"], dtype=np.float32)
        self.instruction = instruction or ""
        self.blend_steps = blend_steps
        self.runtime = AsyncRuntime(self._dream, self._refine, self.config.delta_t, self.asynchronous)
        self.generator = torch.Generator().manual_seed(0)
        self._prev: np.ndarray | None = None
        self._prev_time: float | None = None
        # the data's control rate, which turns the intent's age into steps; every run trained with an
        # intent lag has it saved (runs without one never need it)
        self.fps = state.get("fps")
        if self.config.intent_lag and self.fps is None:
            raise ValueError("run has LimaConfig.intent_lag but no saved 'fps' to measure intent ages with")
        self.lag_clipped = 0  # Refiner calls whose intent was older than LimaConfig.intent_lag (clipped)
        self.blend_skipped = 0  # chunks not blended: no time stamps (or no fps) to place the previous one

    @classmethod
    def load(cls, run: str | Path, instruction: str | None = None, **kw) -> Policy:
        model, state = load_model(run)
        return cls(model, state, instruction, **kw)

    def reset(self, instruction: str | None = None, seed: int = 0) -> None:
        if instruction is not None:
            self.instruction = instruction
        self.runtime.reset()
        self.generator = torch.Generator().manual_seed(seed)
        self._prev, self._prev_time = None, None
        self.lag_clipped = self.blend_skipped = 0

    # --- runtime callbacks -------------------------------------------------------------------------
    def _dream(self, obs: dict) -> torch.Tensor:
        text, mask = self.model.text([self.instruction])
        return self.model.dream(obs["views"], obs["state"], text, mask, self.generator)

    def _refine(self, obs: dict, z_int: torch.Tensor) -> torch.Tensor:
        lag = offset = None
        if self.config.intent_lag:  # the cached intent's age in control steps (lima.intent_lag)
            src = self.runtime.intent_obs or obs
            steps, clipped = lag_steps(obs["time"], src["time"], self.fps, self.config.intent_lag)
            self.lag_clipped += clipped
            lag = torch.tensor([steps])
            if self.config.relative_actions:  # its prior is relative to the intent's own state
                std = self.model.processor.action_std.numpy()
                offset = torch.from_numpy(
                    intent_offset(src["q"].numpy(), obs["q"].numpy(), std)[None]
                ).float()
        z = self.model.refine(z_int, obs["views"], obs["state"], self.generator, lag=lag, offset=offset)
        chunk = self.model.processor.unnormalize(self.model.processor.read_chunk(z))[0]  # (K, 56)
        return chunk + obs["q"] if self.config.relative_actions else chunk

    # --- public --------------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, observation) -> np.ndarray:
        obs = encode_observation(self, observation)
        chunk = self.runtime.step(obs).numpy().astype(np.float64)
        return self._blend(chunk, obs["time"])

    def _blend(self, chunk: np.ndarray, t_now: float | None) -> np.ndarray:
        """Crossfade the start of the new chunk from the previous chunk's continuation: the previous
        chunk advanced by the steps executed since it was issued (the caller may run 1 or 8 of them)."""
        prev, t_prev = self._prev, self._prev_time
        self._prev, self._prev_time = chunk, t_now
        if prev is None:
            return chunk
        if t_now is None or t_prev is None or not self.fps:
            self.blend_skipped += 1  # nowhere to place the previous chunk in time: take the new one
            return chunk
        executed = max(1, round((t_now - t_prev) * self.fps))
        n = min(self.blend_steps, len(chunk) - 1, len(prev) - executed)
        if n < 1:  # the previous chunk has run out
            return chunk
        continuation = prev[executed : executed + n]  # (n, 56) where the previous chunk is now
        w = np.linspace(0.0, 1.0, n + 2)[1:-1, None]  # (n, 1) weights of the new chunk
        out = chunk.copy()
        out[:n] = (1 - w) * continuation + w * chunk[:n]
        self._prev = out
        return out

    def close(self) -> None:
        self.runtime.close()


def encode_observation(policy, observation) -> dict:
    """A rig observation (or a dict with ``images``, ``q``) as a policy's model takes it: each of
    ``policy.cameras`` resized to the model's views and encoded by its frozen tokenizer, the state
    normalized, the raw q and the observation's time (seconds, or None)."""
    images = observation.images if hasattr(observation, "images") else observation["images"]
    q = observation.q if hasattr(observation, "q") else observation["q"]
    missing = [c for c in policy.cameras if c not in images]
    if missing:
        raise ValueError(f"observation lacks camera images {missing}")
    size = policy.config.image_size
    tensors = {}
    for cam in policy.cameras:
        img = images[cam]
        if img.shape[:2] != (size, size):
            img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        tensors[cam] = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].float() / 255.0
    views = policy.model.encode(tensors)
    q = np.asarray(q, np.float32)
    if q.shape != (policy.config.action_dim,):
        raise ValueError(f"observation q must be ({policy.config.action_dim},), got {q.shape}")
    state = torch.from_numpy(((q - policy.state_mean) / policy.state_std)[None])
    return {"views": views, "state": state, "q": torch.from_numpy(q), "time": _obs_time(observation)}


def load_policy(run: str | Path, instruction: str | None = None, **kw):
    """The policy of a trained run: :class:`Policy` for LiMA, :class:`~lima.policy_regression.
    RegressionPolicy` for the regression baseline (``kw`` are LiMA's inference overrides)."""
    model, state = load_model(run)
    if getattr(model.config, "model", "lima") == "regression":
        from lima.policy_regression import RegressionPolicy

        given = {k: v for k, v in kw.items() if v is not None}
        if given:
            raise ValueError(f"{sorted(given)} apply to LiMA runs only, not to the regression head")
        return RegressionPolicy(model, state, instruction)
    return Policy(model, state, instruction, **kw)


def _obs_time(observation) -> float | None:
    """Seconds of an observation: simulated time on the sim rig, the host clock on hardware, None for
    a bare dict (then each intent counts as fresh)."""
    sim = getattr(observation, "sim_time", None)
    if sim is not None:
        return float(sim)
    t_ns = getattr(observation, "t_ns", None)
    return None if t_ns is None else t_ns * 1e-9
