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
        reason, v = self._reason(value, valid, t_ns, now_ns)
        if reason:
            self.counts[reason] += 1
            if reason == "jump":
                self.reset()  # the next good sample starts a fresh segment (and re-anchors)
            return None, reason
        self.last_value, self.last_t_ns = v, t_ns
        return v, ""

    def _reason(self, value, valid: bool, t_ns: int, now_ns: int) -> tuple[str, np.ndarray | None]:
        if value is None:
            return "missing", None
        if not valid:
            return "invalid", None
        if self.kind == "wrist":
            return self._wrist_reason(value, t_ns, now_ns)
        v = np.array(value, dtype=float)
        if not math.isfinite(float(v.sum())):  # any NaN or inf makes the sum non-finite
            return "nonfinite", None
        if now_ns - t_ns > self.config.max_age_s * 1e9:
            return "stale", None
        if t_ns < self.last_t_ns:
            return "out_of_order", None
        if self.last_value is not None:
            d = v - self.last_value
            if max(float(d.max()), -float(d.min())) > self.config.max_glove_jump_rad:
                return "jump", None
        return "", v

    def _wrist_reason(self, value, t_ns: int, now_ns: int) -> tuple[str, np.ndarray | None]:
        vals = value.tolist() if isinstance(value, np.ndarray) else [float(a) for a in value]
        if len(vals) != 7:
            return "nonfinite", None
        x, y, z, qw, qx, qy, qz = vals
        n2 = qw * qw + qx * qx + qy * qy + qz * qz
        if not math.isfinite(x + y + z + n2):
            return "nonfinite", None
        if not 0.25 < n2 < 2.25:
            return "nonfinite", None  # not a rotation: treat like garbage
        if now_ns - t_ns > self.config.max_age_s * 1e9:
            return "stale", None
        if t_ns < self.last_t_ns:
            return "out_of_order", None
        n = math.sqrt(n2)
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
        last = self.last_value
        if last is not None:
            lx, ly, lz, lw, lqx, lqy, lqz = last.tolist()
            d2 = (x - lx) ** 2 + (y - ly) ** 2 + (z - lz) ** 2
            c = abs(lw * qw + lqx * qx + lqy * qy + lqz * qz)
            if (
                d2 > self.config.max_wrist_jump_m**2
                or 2.0 * math.acos(min(1.0, c)) > self.config.max_wrist_jump_rad
            ):
                return "jump", None
        return "", np.array((x, y, z, qw, qx, qy, qz))
