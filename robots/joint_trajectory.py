"""Joint-space keyframe trajectories with minimum-jerk blending between keyframes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.errors import ConfigError
from robots.layout import as_vector


@dataclass(frozen=True)
class JointTrajectory:
    """Keyframes ``q[i]`` (56-vectors) reached at times ``t[i]`` (s, strictly increasing, t[0] = 0)."""

    times: np.ndarray  # (K,)
    keyframes: np.ndarray  # (K, 56)

    def __post_init__(self) -> None:
        t = np.asarray(self.times, float)
        if t.ndim != 1 or len(t) < 1 or t[0] != 0 or np.any(np.diff(t) <= 0):
            raise ConfigError(f"times must start at 0 and increase strictly, got {t}")
        if np.shape(self.keyframes) != (len(t), 56):
            raise ConfigError(f"keyframes must have shape ({len(t)}, 56), got {np.shape(self.keyframes)}")
        for k in self.keyframes:
            as_vector(k, "keyframe")

    @classmethod
    def from_segments(cls, start: np.ndarray, segments: list[tuple[float, np.ndarray]]) -> JointTrajectory:
        """``start`` then (duration, keyframe) segments."""
        times, frames = [0.0], [np.asarray(start, float)]
        for duration, q in segments:
            times.append(times[-1] + float(duration))
            frames.append(np.asarray(q, float))
        return cls(np.array(times), np.stack(frames))

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def at(self, t: float) -> np.ndarray:
        """The 56-vector at time ``t`` (held at the ends)."""
        if t <= 0:
            return self.keyframes[0].copy()
        if t >= self.duration:
            return self.keyframes[-1].copy()
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        s = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        s = s**3 * (
            10 - 15 * s + 6 * s * s
        )  # minimum-jerk profile: zero velocity and acceleration at keyframes
        return self.keyframes[i] + s * (self.keyframes[i + 1] - self.keyframes[i])
