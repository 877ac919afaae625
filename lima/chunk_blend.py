"""Consecutive action chunks blended at their seam, so the commanded trajectory stays continuous.

The new chunk fades in from where the previous one would be now: the previous chunk advanced by the
steps executed since it was issued (the caller may run 1 or 8 of each), counted from the observations'
time stamps at the data's control rate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ChunkBlender"]


class ChunkBlender:
    """Crossfades the first ``blend_steps`` steps of each chunk from the previous chunk's continuation."""

    def __init__(self, blend_steps: int = 4, fps: float | None = None):
        self.blend_steps, self.fps = blend_steps, fps
        self.skipped = 0  # chunks not blended: no time stamps (or no fps) to place the previous one
        self.reset()

    def reset(self) -> None:
        self.previous: np.ndarray | None = None  # the last chunk handed out, as blended
        self.previous_time: float | None = None  # the observation time it was computed at, s
        self.skipped = 0

    def __call__(self, chunk: np.ndarray, t_now: float | None) -> np.ndarray:
        """(K, 56) ``chunk`` computed at time ``t_now`` (s; None: unknown), blended."""
        prev, t_prev = self.previous, self.previous_time
        self.previous, self.previous_time = chunk, t_now
        if prev is None:
            return chunk
        if t_now is None or t_prev is None or not self.fps:
            self.skipped += 1  # nowhere to place the previous chunk in time: take the new one
            return chunk
        executed = max(1, round((t_now - t_prev) * self.fps))
        n = min(self.blend_steps, len(chunk) - 1, len(prev) - executed)
        if n < 1:  # the previous chunk has run out
            return chunk
        continuation = prev[executed : executed + n]  # (n, 56) where the previous chunk is now
        w = np.linspace(0.0, 1.0, n + 2)[1:-1, None]  # (n, 1) weights of the new chunk
        out = chunk.copy()
        out[:n] = (1 - w) * continuation + w * chunk[:n]
        self.previous = out
        return out
