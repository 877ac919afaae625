"""The One-Euro filter (Casiez et al., CHI 2012): low lag when moving, strong smoothing when still.

The cutoff frequency rises with speed, ``fc = min_cutoff + beta * |dx/dt|``; its first-order lag is
``1 / (2 pi fc)``. :attr:`OneEuroFilter.lag_s` reports it for the fastest-moving channel of the last
sample (a channel at rest has no lag to speak of), so the added latency is visible, not guessed.
``beta`` is in Hz per unit of signal speed: choose it for the signal's units (m/s, rad/s).

A NaN channel in the input means "no sample for this channel now": the channel restarts and is taken
as-is on its next sample. So one filter can serve several independent streams (both hands) at once.

The update is compiled (``one_euro_update``) so the retargeter's frame kernel runs the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from robots.errors import ConfigError


@dataclass(frozen=True)
class OneEuroConfig:
    min_cutoff: float = 1.0  # Hz, cutoff when still (lower: smoother, more lag at rest)
    beta: float = 20.0  # Hz per unit/s of speed (higher: less lag when moving)
    d_cutoff: float = 1.0  # Hz, cutoff of the derivative estimate
    enabled: bool = True  # False: pass samples through unchanged

    def __post_init__(self) -> None:
        for name in ("min_cutoff", "d_cutoff"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0 Hz, got {getattr(self, name)}")
        if self.beta < 0:
            raise ConfigError(f"beta must be >= 0, got {self.beta}")

    def as_array(self) -> np.ndarray:
        """(enabled, min_cutoff, beta, d_cutoff), as ``one_euro_update`` reads them."""
        return np.array([float(self.enabled), self.min_cutoff, self.beta, self.d_cutoff])


class FilterState(NamedTuple):
    """A filter's state, the arrays :func:`one_euro_update` updates in place (the retargeter's compiled
    frame kernel reads and writes the same arrays)."""

    x: np.ndarray  # (n,) filtered value per channel
    dx: np.ndarray  # (n,) filtered derivative per channel
    meta: np.ndarray  # (3,) started (0/1), time of the last sample (s), lag of the last sample (s)

    @classmethod
    def zeros(cls, channels: int) -> FilterState:
        return cls(np.zeros(channels), np.zeros(channels), np.zeros(3))


class OneEuroFilter:
    """Filters a vector signal sample by sample; time stamps in seconds. ``channels``: the signal's
    size, allocated now (else at the first sample)."""

    def __init__(self, config: OneEuroConfig | None = None, channels: int = 0):
        self.config = config or OneEuroConfig()
        self.params = self.config.as_array()
        self.state = FilterState.zeros(channels)

    @property
    def meta(self) -> np.ndarray:
        return self.state.meta

    def reset(self) -> None:
        self.state.meta[:] = 0.0

    @property
    def lag_s(self) -> float:
        return float(self.state.meta[2])

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        x = np.asarray(x, dtype=float).reshape(-1)
        if self.state.x.shape != x.shape:
            self.state = FilterState.zeros(x.shape[0])
        out = np.empty_like(x)
        one_euro_update(x, t, self.state.x, self.state.dx, self.state.meta, self.params, out)
        return out


@numba.njit(cache=True)
def one_euro_update(x, t, state_x, state_dx, meta, params, out) -> None:
    """out = filtered x at time t (s); state_x, state_dx, meta (started, t, lag) are updated in place."""
    n = x.shape[0]
    if params[0] == 0.0:  # disabled: pass through
        for i in range(n):
            out[i] = x[i]
        return
    if meta[0] == 0.0 or t <= meta[1]:
        # first sample, or a repeated/out-of-order time stamp: restart from it (never divide by dt <= 0)
        for i in range(n):
            state_x[i], state_dx[i], out[i] = x[i], 0.0, x[i]
        meta[0], meta[1], meta[2] = 1.0, t, 0.0
        return
    min_cutoff, beta, d_cutoff = params[1], params[2], params[3]
    dt = t - meta[1]
    a_d = 1.0 / (1.0 + 1.0 / (2.0 * math.pi * d_cutoff * dt))
    k = 1.0 / (2.0 * math.pi * dt)
    top = -1.0
    for i in range(n):
        delta = x[i] - state_x[i]
        if delta != delta:  # NaN: this channel (re)starts, or has no sample now
            state_x[i], state_dx[i] = x[i], 0.0
            delta = 0.0
        state_dx[i] += a_d * (delta / dt - state_dx[i])
        speed = abs(state_dx[i])
        # alpha = 1 / (1 + tau/dt) with tau = 1 / (2 pi cutoff)  ->  cutoff / (cutoff + 1 / (2 pi dt))
        cutoff = speed * beta + min_cutoff
        state_x[i] += cutoff / (cutoff + k) * delta
        out[i] = state_x[i]
        if speed > top:  # NaN speeds (absent channels) never compare greater
            top = speed
    meta[1] = t
    meta[2] = 1.0 / (2.0 * math.pi * (min_cutoff + beta * (top if top >= 0.0 else 0.0)))
