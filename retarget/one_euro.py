"""The One-Euro filter (Casiez et al., CHI 2012): low lag when moving, strong smoothing when still.

The cutoff frequency rises with speed, ``fc = min_cutoff + beta * |dx/dt|``; its first-order lag is
``1 / (2 pi fc)``. :attr:`OneEuroFilter.lag_s` reports it for the fastest-moving channel of the last
sample (a channel at rest has no lag to speak of), so the added latency is visible, not guessed.
``beta`` is in Hz per unit of signal speed: choose it for the signal's units (m/s, rad/s).

A NaN channel in the input means "no sample for this channel now": the channel restarts and is taken
as-is on its next sample. So one filter can serve several independent streams (both hands) at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OneEuroConfig:
    min_cutoff: float = 1.0  # Hz, cutoff when still (lower: smoother, more lag at rest)
    beta: float = 20.0  # Hz per unit/s of speed (higher: less lag when moving)
    d_cutoff: float = 1.0  # Hz, cutoff of the derivative estimate
    enabled: bool = True  # False: pass samples through unchanged

    def __post_init__(self) -> None:
        for name in ("min_cutoff", "d_cutoff"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 Hz, got {getattr(self, name)}")
        if self.beta < 0:
            raise ValueError(f"beta must be >= 0, got {self.beta}")


class OneEuroFilter:
    """Filters a vector signal sample by sample; time stamps in seconds."""

    def __init__(self, config: OneEuroConfig | None = None):
        self.config = config or OneEuroConfig()
        self.reset()

    def reset(self) -> None:
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t: float | None = None
        self.lag_s = 0.0

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        x = np.asarray(x, dtype=float).reshape(-1)
        if not self.config.enabled:
            return x.copy()
        if self._x is None or self._t is None or t <= self._t:
            # first sample, or a repeated/out-of-order time stamp: restart from it (never divide by dt <= 0)
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), t
            self.lag_s = 0.0
            return x.copy()
        cfg = self.config
        dt = t - self._t
        a_d = 1.0 / (1.0 + 1.0 / (2 * math.pi * cfg.d_cutoff * dt))
        delta = x - self._x
        fresh = np.isnan(delta)
        if fresh.any():  # channels (re)starting, or absent this sample
            self._x[fresh] = x[fresh]
            self._dx[fresh] = 0.0
            delta[fresh] = 0.0
        self._dx += a_d * (delta / dt - self._dx)
        speed = np.abs(self._dx)
        # alpha = 1 / (1 + tau/dt) with tau = 1 / (2 pi cutoff)  ->  cutoff / (cutoff + 1 / (2 pi dt))
        cutoff = speed * cfg.beta + cfg.min_cutoff
        a = cutoff / (cutoff + 1.0 / (2 * math.pi * dt))
        self._x += a * delta
        self._t = t
        top = float(np.fmax.reduce(speed))  # ignores absent (NaN) channels
        self.lag_s = 1.0 / (2 * math.pi * (cfg.min_cutoff + cfg.beta * (top if top == top else 0.0)))
        return self._x.copy()
