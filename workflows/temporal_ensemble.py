"""Temporal ensembling of action chunks (ACT, Zhao et al. 2023): a chunk is asked for at every control
step, and the action sent is the weighted mean of what every chunk still running predicts for it.

Executing a prefix of one chunk and then jumping to the next makes each chunk's error the command's
error for that stretch, and the seam between chunks a step. Averaging the overlapping predictions for
the same step (up to K of them) cancels part of the independent error of each and leaves no seam: what
a small regression model places to a centimetre on average it then commands to less. ACT's weights
``exp(-m * i)``, ``i = 0`` for the oldest prediction: ``m > 0`` favours the older chunks (a smoother
command, ACT's choice), ``m = 0`` is the plain mean, and ``m < 0`` favours the newest chunk, which has
seen the latest state (a faster correction, still without seams).

The caller executes one action per call: the ensemble counts its calls as control steps
(:class:`workflows.chunk_execution.ChunkExecution` with ``ensemble``).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from robots.errors import ConfigError

__all__ = ["TemporalEnsemble"]


class TemporalEnsemble:
    """The weighted mean over the chunks still running of their predictions for the current step."""

    def __init__(self, m: float = 0.01):
        if not np.isfinite(m):
            raise ConfigError(f"temporal ensemble weight m must be a finite number, got {m}")
        self.m = m
        self.reset()

    def reset(self) -> None:
        self._chunks: deque[tuple[int, np.ndarray]] = deque()  # (step it was issued at, (K, D) chunk)
        self._step = 0

    def __call__(self, chunk: np.ndarray) -> np.ndarray:
        """(K, D) ``chunk`` issued now; returns (1, D), the action for this step."""
        chunk = np.asarray(chunk, dtype=float)
        if chunk.ndim != 2 or len(chunk) == 0:
            raise ConfigError(f"temporal ensemble needs a (K, D) chunk, got shape {chunk.shape}")
        self._chunks.append((self._step, chunk))
        while self._step - self._chunks[0][0] >= len(self._chunks[0][1]):  # that chunk has run out
            self._chunks.popleft()
        preds = np.stack([c[self._step - t0] for t0, c in self._chunks])  # (N, D), oldest first
        e = -self.m * np.arange(len(preds))
        w = np.exp(e - e.max())  # the same weights once normalized, and no overflow for m << 0
        self._step += 1
        return (w @ preds / w.sum())[None]
