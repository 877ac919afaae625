"""Checks on each operator sample before it may move the robot.

A sample that is missing, flagged invalid by its device, non-finite, older than ``max_age_s``, older
than the last accepted one (out of order), or that jumps further than a human could move in one
sample, is refused: that side holds its last command and the reason is flagged. The next good sample
after a refusal re-anchors the mapping (see ``Retargeter``), so resuming never jumps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GuardConfig:
    max_age_s: float = 0.1  # samples older than this are stale
    max_wrist_jump_m: float = 0.08  # per accepted sample
    max_wrist_jump_rad: float = 0.6  # per accepted sample
    max_glove_jump_rad: float = 1.2  # per accepted sample, any angle

    def __post_init__(self) -> None:
        for name in ("max_age_s", "max_wrist_jump_m", "max_wrist_jump_rad", "max_glove_jump_rad"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


class SampleGuard:
    """Stateful guard for one stream (one side's wrist, or one side's glove)."""

    def __init__(self, kind: str, config: GuardConfig):
        if kind not in ("wrist", "glove"):
            raise ValueError(f"kind must be 'wrist' or 'glove', got {kind!r}")
        self.kind, self.config = kind, config
        self.last_value: np.ndarray | None = None
        self.last_t_ns = -1
        self.counts = {"missing": 0, "invalid": 0, "nonfinite": 0, "stale": 0, "out_of_order": 0, "jump": 0}

    def reset(self) -> None:
        self.last_value, self.last_t_ns = None, -1

    def check(
        self, value: np.ndarray | None, valid: bool, t_ns: int, now_ns: int
    ) -> tuple[np.ndarray | None, str]:
        """(accepted value or None, reason). A repeated sample (same time stamp) is accepted as-is."""
        reason = self._reason(value, valid, t_ns, now_ns)
        if reason:
            self.counts[reason] += 1
            if reason == "jump":
                self.reset()  # the next good sample starts a fresh segment (and re-anchors)
            return None, reason
        v = np.array(value, dtype=float)
        if self.kind == "wrist":
            v[3:] /= math.sqrt(float(v[3:] @ v[3:]))
        self.last_value, self.last_t_ns = v, t_ns
        return v, ""

    def _reason(self, value, valid: bool, t_ns: int, now_ns: int) -> str:
        if value is None:
            return "missing"
        if not valid:
            return "invalid"
        v = np.asarray(value, dtype=float)
        if not math.isfinite(float(v.sum())):  # any NaN or inf makes the sum non-finite
            return "nonfinite"
        if self.kind == "wrist" and not 0.25 < float(v[3:] @ v[3:]) < 2.25:
            return "nonfinite"  # not a rotation: treat like garbage
        if now_ns - t_ns > self.config.max_age_s * 1e9:
            return "stale"
        if t_ns < self.last_t_ns:
            return "out_of_order"
        if self.last_value is not None:
            if self.kind == "wrist":
                d = v[:3] - self.last_value[:3]
                q1 = v[3:]
                c = abs(float(self.last_value[3:] @ q1)) / math.sqrt(float(q1 @ q1))
                dr = 2.0 * math.acos(min(1.0, c))
                if float(d @ d) > self.config.max_wrist_jump_m**2 or dr > self.config.max_wrist_jump_rad:
                    return "jump"
            elif float(np.max(np.abs(v - self.last_value))) > self.config.max_glove_jump_rad:
                return "jump"
        return ""
