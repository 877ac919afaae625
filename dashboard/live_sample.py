"""``LiveSample``: one control tick as the dashboard shows it, built on the control thread.

Everything here is a copy or a fresh array the producer no longer touches, so the dashboard thread can
read it while the loop goes on. Building one costs a few small array copies (images are passed by
reference: the rig renders a new array per observation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from retarget.operator_frame import OperatorFrame
from retarget.retargeter import RetargetResult
from robots.rig import Observation


@dataclass(frozen=True)
class LiveSample:
    t_ns: int  # when the tick's state was read, time.monotonic_ns()
    step: int  # control step within the current episode or rollout
    q: np.ndarray  # (56,) measured joint positions
    command: np.ndarray | None  # (56,) joint targets sent this tick
    images: dict[str, np.ndarray]  # camera -> (H, W, 3) uint8
    object_poses: dict[str, np.ndarray] = field(default_factory=dict)  # body name -> (7,) xyz + wxyz
    operator: OperatorFrame | None = None  # what the operator did this tick (teleoperation only)
    diagnostics: dict[str, float | int | str] = field(default_factory=dict)  # retarget / policy figures
    origin: str = "teleop"  # who produced it: "teleop" or "rollout"


def retarget_diagnostics(result: RetargetResult) -> dict[str, float | int | str]:
    """The retargeter's per-frame report, flattened to named numbers."""
    d: dict[str, float | int | str] = {
        "retarget_ms": result.compute_s * 1e3,
        "filter_lag_ms": result.filter_lag_s * 1e3,
    }
    for side, s in result.sides.items():
        d[f"{side}_ik_mm"] = s.ik_position_error * 1e3
        d[f"{side}_ik_deg"] = float(np.degrees(s.ik_rotation_error))
        d[f"{side}_arm_hold"] = s.arm_hold or "-"
        d[f"{side}_hand_hold"] = s.hand_hold or "-"
        d[f"{side}_clamped"] = s.clamped
        d[f"{side}_rate_limited"] = s.rate_limited
    return d


def sample_from_tick(
    k: int,
    obs: Observation,
    result: RetargetResult | None = None,
    *,
    operator: OperatorFrame | None = None,
    objects: dict[str, np.ndarray] | None = None,
    extra: dict[str, float | int | str] | None = None,
    origin: str = "teleop",
) -> LiveSample:
    diag = retarget_diagnostics(result) if result is not None else {}
    if extra:
        diag.update(extra)
    return LiveSample(
        t_ns=obs.t_ns,
        step=k,
        q=obs.q.copy(),
        command=None if result is None else result.command.copy(),
        images=dict(obs.images),
        object_poses=objects or {},
        operator=operator,
        diagnostics=diag,
        origin=origin,
    )
