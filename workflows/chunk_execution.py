"""How a policy's action chunks become commands, one control period each.

Either the first ``execute_steps`` actions of each chunk are sent before the policy is asked again (the
default, as most chunking policies are evaluated), or, with ``ensemble``, the policy is asked every
step and the action sent is the temporal ensemble of every chunk still running
(:mod:`workflows.temporal_ensemble`). The evaluator, the real-rig evaluation and DAgger takeovers all
execute chunks through this, so a policy is rolled out the same way wherever it drives.
"""

from __future__ import annotations

import numpy as np

from robots.errors import ConfigError
from workflows.temporal_ensemble import TemporalEnsemble

__all__ = ["ChunkExecution", "parse_execution"]


class ChunkExecution:
    """The queue of actions the rig is sent from the chunks it is handed."""

    def __init__(self, execute_steps: int = 8, ensemble: float | None = None):
        if execute_steps < 1:
            raise ConfigError(f"execute_steps must be >= 1, got {execute_steps}")
        if ensemble is not None and execute_steps != 1:
            raise ConfigError(
                "a temporal ensemble asks for a chunk every step: execute_steps must be 1, "
                f"got {execute_steps}"
            )
        self.execute_steps = execute_steps
        self._ensemble = None if ensemble is None else TemporalEnsemble(ensemble)
        self._queue: list[np.ndarray] = []

    def reset(self) -> None:
        """A new episode: nothing queued, no chunk running."""
        self._queue = []
        if self._ensemble is not None:
            self._ensemble.reset()

    @property
    def needs_chunk(self) -> bool:
        """True when the policy must be asked before the next command."""
        return not self._queue

    def add(self, chunk: np.ndarray) -> None:
        """Queue what (K, D) ``chunk``, issued now, makes the rig do."""
        chunk = np.asarray(chunk, dtype=float)
        self._queue = list(chunk[: self.execute_steps] if self._ensemble is None else self._ensemble(chunk))

    def pop(self) -> np.ndarray:
        """The next command."""
        return self._queue.pop(0)


def parse_execution(text: str) -> tuple[int, float | None]:
    """``N`` (N actions per chunk) or ``ensM`` (a chunk every step, ensembled with weight M), as
    (execute_steps, ensemble) for :class:`ChunkExecution`: the benchmarks' command-line spelling."""
    try:
        steps, m = (1, float(text.removeprefix("ens"))) if text.startswith("ens") else (int(text), None)
        ChunkExecution(steps, m)
    except (ValueError, ConfigError) as err:
        raise ConfigError(f"execution {text!r}: want N >= 1 actions per chunk or ensM with M finite") from err
    return steps, m
