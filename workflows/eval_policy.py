"""The interface every policy under closed-loop evaluation answers (:mod:`workflows.evaluate`):
``reset(seed, instruction)``, ``act(observation) -> (K, 56)``, whether it needs camera images and
whether it is done. Its implementations: :mod:`workflows.eval_policies`, :mod:`workflows.lerobot_baseline`."""

from __future__ import annotations

import abc

import numpy as np

__all__ = ["EvalPolicy"]


class EvalPolicy(abc.ABC):
    """A policy the evaluator can roll out on the simulated rig."""

    name: str = ""
    needs_images: bool = True  # False: the evaluator may skip rendering for this policy

    @abc.abstractmethod
    def reset(self, seed: int, instruction: str) -> None:
        """Start a trial (the rig has just been reset with ``seed``)."""

    @abc.abstractmethod
    def act(self, observation) -> np.ndarray:
        """(K, 56) joint targets; the evaluator executes a prefix and asks again."""

    def done(self) -> bool:
        """True when the policy has nothing more to do this trial (scripts and replays end)."""
        return False

    def timing(self) -> dict[str, float]:
        """Inference-time figures of the trial so far (seconds)."""
        return {}

    def trial_notes(self) -> list[str]:
        return []

    def close(self) -> None:  # noqa: B027  (optional hook)
        """Release threads and models."""
