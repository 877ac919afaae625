"""``Policy``: a trained LiMA run behind ``load / reset / act``, used by the evaluator, the dashboard
and the real rig alike.

``act(observation)`` takes a rig :class:`~robots.rig.Observation` (or a dict with ``images``, ``q``)
and returns the next action chunk, (K, 56) absolute joint targets, de-normalized (a run trained on
relative chunks gets the measured q added back). Calls go through the asynchronous runtime (Dreamer
every ``delta_t`` calls, Refiner every call). Consecutive chunks are blended over ``blend_steps`` so the
commanded trajectory stays continuous at chunk boundaries (:mod:`lima.chunk_blend`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from lima.batching import intent_offset
from lima.checkpoint import load_model
from lima.chunk_blend import ChunkBlender
from lima.held_objects import ReadoutHolds, readout_layout
from lima.intent_lag import lag_steps
from lima.observation import encode_observation, saved_velocity_stats
from lima.runtime import CPU_THREADS, AsyncRuntime, RuntimeThreads
from robots.errors import ConfigError


class Policy(ReadoutHolds):
    def __init__(
        self,
        model,
        state: dict,
        instruction: str | None = None,
        blend_steps: int = 4,
        sampling_noise: float | None = None,
        asynchronous: bool | None = None,
        threads: RuntimeThreads | None = None,
    ):
        """``sampling_noise`` (the bridge sampler's noise scale, 0 = deterministic) and ``asynchronous``
        (False: the Dreamer on every call) override the run's inference settings; None keeps them.
        ``threads``: where the runtime's compute runs on a CPU (default :data:`CPU_THREADS`)."""
        import dataclasses

        self.model, self.state_info = model, state
        if sampling_noise is not None:  # BridgeConfig validates the value
            model.bridge.config = dataclasses.replace(model.bridge.config, sampling_noise=sampling_noise)
        self.config = model.config
        self.asynchronous = self.config.asynchronous if asynchronous is None else asynchronous
        self.cameras = tuple(state["cameras"])
        self.state_mean = np.asarray(state["state_mean"], dtype=np.float32)
        self.state_std = np.asarray(state["state_std"], dtype=np.float32)
        self.velocity_stats = saved_velocity_stats(self.config, state)  # None: no velocity input
        self.instruction = instruction or ""
        self.runtime = AsyncRuntime(self._dream, self._refine, self.config.delta_t, self.asynchronous,
                                    threads if threads is not None else CPU_THREADS)  # fmt: skip
        self.generator = torch.Generator().manual_seed(0)
        # the data's control rate, which turns the intent's age into steps; every run trained with an
        # intent lag has it saved (runs without one never need it)
        self.fps = state.get("fps")
        if self.config.intent_lag and self.fps is None:
            raise ConfigError("run has LimaConfig.intent_lag but no saved 'fps' to measure intent ages with")
        self.lag_clipped = 0  # Refiner calls whose intent was older than LimaConfig.intent_lag (clipped)
        self.blender = ChunkBlender(blend_steps, self.fps)
        self._init_readout()  # a chunk Refiner's object read-out: held objects, keep_readout

    @classmethod
    def load(cls, run: str | Path, instruction: str | None = None, **kw) -> Policy:
        model, state = load_model(run)
        return cls(model, state, instruction, **kw)

    def reset(self, instruction: str | None = None, seed: int = 0) -> None:
        if instruction is not None:
            self.instruction = instruction
        self.runtime.reset()
        self.generator = torch.Generator().manual_seed(seed)
        self.blender.reset()
        self.lag_clipped = 0
        self.held.reset()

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
        objects, q = obs.get("objects"), obs["q"].numpy()
        if objects is None and self.held and self.held.positions is not None:
            objects = torch.from_numpy(self.held.layout(q))
        reads = self.keep_readout or (self.held and self.held.positions is None) or objects is not None
        z = self.model.refine(z_int, obs["views"], obs["state"], self.generator, lag=lag, offset=offset,
                              velocity=obs.get("velocity"), objects=objects,
                              return_objects=bool(reads))  # fmt: skip
        if reads:
            z, read = z
            read = read[0].numpy()
            if self.held and self.held.positions is None:  # the trial's first call: nothing covers them
                self.held.remember(read)
            self.last_readout = read.astype(np.float64)
        chunk = self.model.processor.unnormalize(self.model.processor.read_chunk(z))[0]  # (K, 56)
        return chunk + obs["q"] if self.config.relative_actions else chunk

    # --- public --------------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, observation, objects: np.ndarray | None = None) -> np.ndarray:
        """(K, 56) joint targets. ``objects``: (3 n,) the task objects' positions (metres, world frame,
        in the recorded order) given to a chunk Refiner with a read-out in place of its placing."""
        obs = encode_observation(self, observation)
        if objects is not None:
            c = self.config
            obs["objects"] = torch.from_numpy(
                readout_layout(objects, obs["q"].numpy(), c.object_dims, c.object_offsets)
            )
        chunk = self.runtime.step(obs).numpy().astype(np.float64)
        return self.blender(chunk, obs["time"])

    @property
    def blend_skipped(self) -> int:
        """Chunks not blended this trial: no time stamps (or no fps) to place the previous one."""
        return self.blender.skipped

    def close(self) -> None:
        self.runtime.close()


def load_policy(run: str | Path, instruction: str | None = None, **kw):
    """The policy of a trained run: :class:`Policy` for LiMA, :class:`~lima.policy_regression.
    RegressionPolicy` for the regression baseline (``kw`` are LiMA's inference overrides)."""
    model, state = load_model(run)
    if getattr(model.config, "model", "lima") == "regression":
        from lima.policy_regression import RegressionPolicy

        given = {k: v for k, v in kw.items() if v is not None}
        if given:
            raise ConfigError(f"{sorted(given)} apply to LiMA runs only, not to the regression head")
        return RegressionPolicy(model, state, instruction)
    return Policy(model, state, instruction, **kw)
