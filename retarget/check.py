"""Replays operator frames through a Retargeter and reports what a person checking a session wants to
know: per-joint range coverage, clamps, holds (by reason), IK residuals, compute latency and filter lag.

The input is any iterable of :class:`OperatorFrame` (``lima-retarget check`` builds them from a
recording); the retargeter's own command is fed back as the robot state, as on a rig that tracks well.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from retarget.operator_frame import SIDES, OperatorFrame
from retarget.retargeter import Retargeter
from robots.errors import ConfigError
from robots.layout import ARM_SLICES, HAND_SLICES, JOINT_NAMES, joint_limits


@dataclass
class CheckReport:
    frames: int
    coverage: dict[str, float]  # joint -> fraction of its range the commands visited
    clamp_frames: dict[str, int]  # side -> frames with at least one clamped joint
    holds: dict[str, dict[str, int]]  # "left_arm" etc. -> reason -> frames
    ik_position_error_m: dict[str, float] = field(default_factory=dict)  # median / p99 / max
    compute_ms: dict[str, float] = field(default_factory=dict)  # median / p99
    filter_lag_ms: float = 0.0  # median
    pinch_frames: int = 0

    def to_json(self) -> dict:
        return self.__dict__.copy()

    def format(self) -> str:
        lines = [f"frames: {self.frames}"]
        for side in SIDES:
            for limb, sl in (("arm", ARM_SLICES[side]), ("hand", HAND_SLICES[side])):
                cov = [self.coverage[n] for n in JOINT_NAMES[sl]]
                worst = JOINT_NAMES[sl][int(np.argmin(cov))]
                held = self.holds[f"{side}_{limb}"] or "none"
                lines.append(
                    f"{side} {limb}: range coverage mean {np.mean(cov):.0%}, "
                    f"min {np.min(cov):.0%} ({worst}); holds {held}"
                )
            lines.append(f"{side}: frames with clamped joints {self.clamp_frames[side]}")
        e = self.ik_position_error_m
        if e:
            lines.append(
                f"IK position residual: median {e['median'] * 1e3:.2f} mm, p99 {e['p99'] * 1e3:.2f} mm, "
                f"max {e['max'] * 1e3:.2f} mm"
            )
        c = self.compute_ms
        lines.append(f"retarget compute: median {c['median']:.3f} ms, p99 {c['p99']:.3f} ms per frame")
        lines.append(
            f"filter lag: median {self.filter_lag_ms:.1f} ms; pinch-refined frames: {self.pinch_frames}"
        )
        return "\n".join(lines)


def check_frames(retargeter: Retargeter, frames: Iterable[OperatorFrame], q_start: np.ndarray) -> CheckReport:
    retargeter.reset(q_start)
    lim = joint_limits()
    lo = np.full(len(JOINT_NAMES), np.inf)
    hi = np.full(len(JOINT_NAMES), -np.inf)
    holds = {f"{s}_{limb}": Counter() for s in SIDES for limb in ("arm", "hand")}
    clamps = dict.fromkeys(SIDES, 0)
    ik_err, compute, lag = [], [], []
    n = pinch = 0
    for frame in frames:
        res = retargeter.step(frame, now_ns=frame.t_ns)
        n += 1
        lo, hi = np.minimum(lo, res.command), np.maximum(hi, res.command)
        compute.append(res.compute_s * 1e3)
        lag.append(res.filter_lag_s * 1e3)
        for s in SIDES:
            d = res.sides[s]
            if d.arm_hold:
                holds[f"{s}_arm"][d.arm_hold.split(":")[0]] += 1
            else:
                ik_err.append(d.ik_position_error)
            if d.hand_hold:
                holds[f"{s}_hand"][d.hand_hold.split(":")[0]] += 1
            clamps[s] += int(d.clamped > 0)
            pinch += int(d.pinch_finger is not None)
    if n == 0:
        raise ConfigError("no frames to check")
    span = lim.upper - lim.lower
    coverage = {name: float(np.clip((hi[i] - lo[i]) / span[i], 0, 1)) for i, name in enumerate(JOINT_NAMES)}
    err = np.array(ik_err) if ik_err else np.array([np.nan])
    return CheckReport(
        frames=n,
        coverage=coverage,
        clamp_frames=clamps,
        holds={k: dict(v) for k, v in holds.items()},
        ik_position_error_m={
            "median": float(np.median(err)),
            "p99": float(np.percentile(err, 99)),
            "max": float(np.max(err)),
        },
        compute_ms={"median": float(np.median(compute)), "p99": float(np.percentile(compute, 99))},
        filter_lag_ms=float(np.median(lag)),
        pinch_frames=pinch,
    )
