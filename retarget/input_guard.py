"""Checks on each operator sample before it may move the robot.

A sample that is missing, flagged invalid by its device, non-finite, older than ``max_age_s``, older
than the last accepted one (out of order), or that jumps further than a human could move in one
sample, is refused: that side holds its last command and the reason is flagged. The next good sample
after a refusal re-anchors the mapping (see ``Retargeter``), so resuming never jumps.

The checks are compiled (``check_sample``) so the retargeter's frame kernel runs the same code;
:class:`SampleGuard` is the Python face of one stream's guard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from robots.errors import ConfigError

# refusal reasons, by the code the compiled check returns (0 = accepted)
REASONS = ("", "missing", "invalid", "nonfinite", "stale", "out_of_order", "jump")


@dataclass(frozen=True)
class GuardConfig:
    max_age_s: float = 0.1  # samples older than this are stale
    max_wrist_jump_m: float = 0.08  # per accepted sample
    max_wrist_jump_rad: float = 0.6  # per accepted sample
    max_glove_jump_rad: float = 1.2  # per accepted sample, any angle

    def __post_init__(self) -> None:
        for name in ("max_age_s", "max_wrist_jump_m", "max_wrist_jump_rad", "max_glove_jump_rad"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")

    def as_array(self) -> np.ndarray:
        """The limits in the order ``check_sample`` reads them."""
        return np.array(
            [self.max_age_s * 1e9, self.max_wrist_jump_m, self.max_wrist_jump_rad, self.max_glove_jump_rad]
        )


class GuardState(NamedTuple):
    """A guard's state, the arrays :func:`check_sample` updates in place (the retargeter's compiled frame
    kernel reads and writes the same arrays, one row per side)."""

    last: np.ndarray  # (7,) wrist pose or (20,) glove angles: the last accepted sample
    last_t: np.ndarray  # (2,) int64: its time stamp (ns) and whether there is one (0/1)

    @classmethod
    def empty(cls, kind: str) -> GuardState:
        return cls(np.zeros(7 if kind == "wrist" else 20), np.array([-1, 0], dtype=np.int64))


class SampleGuard:
    """Stateful guard for one stream (one side's wrist, or one side's glove). ``state``: the arrays to
    keep the state in (the retargeter's kernel shares them); a new, empty one by default."""

    def __init__(self, kind: str, config: GuardConfig, state: GuardState | None = None):
        if kind not in ("wrist", "glove"):
            raise ConfigError(f"kind must be 'wrist' or 'glove', got {kind!r}")
        self.kind, self.config = kind, config
        self.params = config.as_array()
        self.state = state if state is not None else GuardState.empty(kind)
        if self.state.last.shape != GuardState.empty(kind).last.shape or self.state.last_t.shape != (2,):
            raise ConfigError(f"a {kind} guard's state must be ({self.state.last.shape}, (2,)) arrays")
        self.counts = {r: 0 for r in REASONS[1:]}

    @property
    def last_value(self) -> np.ndarray | None:
        return self.state.last.copy() if self.state.last_t[1] else None

    def reset(self) -> None:
        self.state.last_t[:] = (-1, 0)

    def check(
        self, value: np.ndarray | None, valid: bool, t_ns: int, now_ns: int
    ) -> tuple[np.ndarray | None, str]:
        """(accepted value or None, reason). A repeated sample (same time stamp) is accepted as-is."""
        if value is None:
            self.counts["missing"] += 1
            return None, "missing"
        v = np.array(value, dtype=float).reshape(-1)
        if v.shape != self.state.last.shape:
            self.counts["nonfinite"] += 1
            return None, "nonfinite"
        code = check_sample(
            v,
            True,
            valid,
            t_ns,
            now_ns,
            self.state.last,
            self.state.last_t,
            self.params,
            self.kind == "wrist",
        )
        if code:
            self.counts[REASONS[code]] += 1
            return None, REASONS[code]
        return v, ""


@numba.njit(cache=True)
def check_sample(v, present, valid, t_ns, now_ns, last, last_t, params, wrist) -> int:  # noqa: C901  (one compiled check per sample, each reason a branch)
    """0 if ``v`` is accepted (a wrist quaternion is normalized in place), else the reason's code.

    ``last`` / ``last_t`` (time, has-one) hold the last accepted sample and are updated; a jump resets
    them, so the next good sample starts a fresh segment (and re-anchors).
    """
    if not present:
        return 1
    if not valid:
        return 2
    s = 0.0
    for i in range(v.shape[0]):
        s += v[i]
    if not math.isfinite(s):  # any NaN or inf makes the sum non-finite
        return 3
    if wrist:
        n2 = v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]
        if not 0.25 < n2 < 2.25:
            return 3  # not a rotation: treat like garbage
    if now_ns - t_ns > params[0]:
        return 4
    if t_ns < last_t[0]:
        return 5
    if wrist:
        n = math.sqrt(n2)
        for i in range(3, 7):
            v[i] /= n
    if last_t[1]:
        if wrist:
            d2 = (v[0] - last[0]) ** 2 + (v[1] - last[1]) ** 2 + (v[2] - last[2]) ** 2
            c = abs(last[3] * v[3] + last[4] * v[4] + last[5] * v[5] + last[6] * v[6])
            jump = d2 > params[1] ** 2 or 2.0 * math.acos(min(1.0, c)) > params[2]
        else:
            jump = False
            for i in range(v.shape[0]):
                if abs(v[i] - last[i]) > params[3]:
                    jump = True
        if jump:
            last_t[0], last_t[1] = -1, 0
            return 6
    for i in range(v.shape[0]):
        last[i] = v[i]
    last_t[0], last_t[1] = t_ns, 1
    return 0
