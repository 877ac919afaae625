"""``RegressionPolicy``: a trained regression-baseline run behind the same ``reset / act / close`` as
:class:`~lima.policy.Policy`, so the evaluator, ``lima check`` and the dashboard run it alike.

``act`` encodes the views with the run's frozen tokenizer, predicts one chunk (a single forward pass, or
with flow matching one sample drawn from the generator ``reset`` seeds; no runtime) and returns (K, 56)
absolute joint targets: the predicted deltas added to the measured q. ``act(observation, objects)``
hands a head with an object read-out the objects' positions from elsewhere (the simulator's, to measure
how much of a policy's error is perception) in place of what its read-out places; with
``keep_readout`` set, ``last_readout`` holds what the read-out placed at the last call.

``hold_objects`` names objects (indices in the recorded order) that stay where they stand until the task
puts something on them, as Stack Cup's blue cup does: the read-out's first placing of them in a trial,
made while nothing covers them, is kept for the whole trial (their offsets to the wrist follow the
wrist by kinematics). Once the carried object is over such an object it hides it from the cameras, and
the read-out's placing of it drifts by about a centimetre then (``bench_readout_oracle``).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from lima.object_targets import readout_targets
from lima.observation import encode_observation, saved_velocity_stats
from robots.errors import ConfigError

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
        self._wrists = None  # forward kinematics for the read-out's wrist offsets, built when needed
        self.keep_readout = False  # True: each act also stores the read-out's positions (metres)
        self.last_readout: np.ndarray | None = None
        self.hold_objects: tuple[int, ...] = ()  # objects whose first read-out of a trial is kept
        self._held: np.ndarray | None = None  # (3 n,) the trial's first read-out positions, metres

    def reset(self, instruction: str | None = None, seed: int = 0) -> None:
        if instruction is not None:
            self.instruction = instruction
        self.inference_s = []
        self.generator = torch.Generator().manual_seed(seed)
        self._held = None

    @torch.no_grad()
    def act(self, observation, objects: np.ndarray | None = None) -> np.ndarray:
        """(K, 56) joint targets. ``objects``: (3 n,) the task objects' positions (metres, world frame,
        in the recorded order) given to the head in place of its read-out's."""
        t0 = time.perf_counter()
        obs = encode_observation(self, observation)
        placed, read = None, None
        if objects is not None:
            placed = torch.from_numpy(self._readout_layout(objects, obs["q"]))
        elif self.hold_objects:
            read = self.model.predict_objects(obs["views"], obs["state"], obs.get("velocity"))[0].numpy()
            placed = torch.from_numpy(self._with_held(read, obs["q"]))
        chunk = self.model.predict(
            obs["views"], obs["state"], self.generator, obs.get("velocity"), objects=placed
        )
        chunk = self.model.processor.unnormalize(chunk)[0]  # (K, 56)
        if self.config.relative_actions:
            chunk = chunk + obs["q"]
        self.inference_s.append(time.perf_counter() - t0)
        if self.keep_readout:  # outside the timing: a diagnostic, not part of the policy
            if read is None:
                read = self.model.predict_objects(obs["views"], obs["state"], obs.get("velocity"))[0].numpy()
            self.last_readout = read.astype(np.float64)  # (object_dims,)
        return chunk.numpy().astype(np.float64)

    def _readout_layout(self, objects: np.ndarray, q: torch.Tensor) -> np.ndarray:
        """(1, object_dims): positions as the read-out places them (with ``object_offsets``, each
        object's offset to the right wrist of ``q`` beside them)."""
        if not self.config.object_dims:
            raise ConfigError("this head has no object read-out to hand positions to (object_aux = 0)")
        objects = np.asarray(objects, dtype=np.float32).reshape(1, -1)
        wants = self.config.object_dims // (2 if self.config.object_offsets else 1)
        if objects.shape[1] != wants:
            raise ConfigError(
                f"the head reads {wants // 3} objects' positions ({wants} values), got {objects.shape[1]}"
            )
        if self.config.object_offsets and self._wrists is None:
            from robots.wrist_positions import WristPositions

            self._wrists = WristPositions()
        return readout_targets(objects, q.numpy()[None], self._wrists if self.config.object_offsets else None)

    def _with_held(self, read: np.ndarray, q: torch.Tensor) -> np.ndarray:
        """(1, object_dims): the read-out's placing ``read`` (metres) with the held objects where the
        trial's first call placed them."""
        n = self.config.object_dims // (6 if self.config.object_offsets else 3)
        bad = [i for i in self.hold_objects if not 0 <= i < n]
        if bad:
            raise ConfigError(f"hold_objects {bad} name no object: the read-out places {n} (0..{n - 1})")
        if self._held is None:
            self._held = read[: 3 * n].copy()
        held = self._readout_layout(self._held, q)[0]  # positions, and offsets to this q's wrist
        out = read.astype(np.float32).copy()
        for i in self.hold_objects:
            for start in (0, 3 * n) if self.config.object_offsets else (0,):
                out[start + 3 * i : start + 3 * i + 3] = held[start + 3 * i : start + 3 * i + 3]
        return out[None]

    def close(self) -> None:
        pass
