"""Open-loop check of a trained run: its chunks on recorded frames against the recorded chunks, beside
the chunk "hold the current pose".

A policy whose chunks, on frames like those it was trained on, are no closer to what the demonstrator
did than simply holding still cannot work in closed loop, whatever its training loss says. This check
takes seconds and needs no simulation, so it is the first thing to run on a new run (``lima check``).
Each sampled frame goes through :class:`~lima.policy.Policy` exactly as a live observation would (fresh
runtime, so the Dreamer runs on that frame); errors are mean absolute joint errors over the chunk, rad,
and, for the arms, the distance between the wrist sites the two chunks put the arm at, cm (forward
kinematics of the simulated rig), which says whether the policy is precise enough for the task.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robots.layout import JOINT_NAMES, LEFT_ARM, LEFT_HAND, RIGHT_ARM, RIGHT_HAND

PARTS = {"left_arm": LEFT_ARM, "right_arm": RIGHT_ARM, "left_hand": LEFT_HAND, "right_hand": RIGHT_HAND}


@dataclass
class OpenLoopReport:
    samples: int
    policy_error: dict[str, float]  # part -> mean |chunk - recorded chunk|, rad
    hold_error: dict[str, float]  # part -> mean |current state - recorded chunk|, rad
    # arm side -> mean distance between the wrist sites of the chunk and the recorded chunk, cm
    wrist_error_cm: dict[str, float] = field(default_factory=dict)
    wrist_hold_cm: dict[str, float] = field(default_factory=dict)  # the same for holding still

    def ratio(self, part: str) -> float:
        """Policy error over hold-still error: below 1 the policy predicts the motion better than nothing.
        NaN for a part that never moves in the sampled frames (nothing to predict)."""
        hold = self.hold_error[part]
        return self.policy_error[part] / hold if hold > 1e-9 else float("nan")

    def format_table(self) -> str:
        lines = [
            f"open loop on {self.samples} recorded frames: mean |error| over the chunk, rad",
            "",
            "| part | policy | hold still | policy / hold |",
            "|---|---|---|---|",
        ]
        for part in PARTS:
            p, h = self.policy_error[part], self.hold_error[part]
            r = self.ratio(part)
            shown = "- (does not move)" if np.isnan(r) else f"{r:.2f}"
            lines.append(f"| {part} | {p:.4f} | {h:.4f} | {shown} |")
        if self.wrist_error_cm:
            lines += ["", "| wrist | policy (cm) | hold still (cm) |", "|---|---|---|"]
            for side, cm in self.wrist_error_cm.items():
                lines.append(f"| {side} | {cm:.2f} | {self.wrist_hold_cm[side]:.2f} |")
        return "\n".join(lines)


class WristPositions:
    """Wrist positions (the rig's wrist sites, the frame retargeting steers) of 56-vectors, by forward
    kinematics of the simulated rig's model."""

    def __init__(self):
        import mujoco

        from robots.mjcf_scene import build_rig_spec, wrist_site

        self._mj = mujoco
        self.model = build_rig_spec().compile()
        self.data = mujoco.MjData(self.model)
        self.qadr = np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in JOINT_NAMES])
        self.flange = {s: self.model.site(wrist_site(s)).id for s in ("left", "right")}

    def positions(self, qs: np.ndarray) -> dict[str, np.ndarray]:
        """(K, 56) joint vectors -> side -> (K, 3) wrist-site positions, m."""
        out = {s: np.empty((len(qs), 3)) for s in self.flange}
        for k, q in enumerate(qs):
            self.data.qpos[self.qadr] = q
            self._mj.mj_kinematics(self.model, self.data)
            for side, body in self.flange.items():
                out[side][k] = self.data.site_xpos[body]
        return out


def open_loop_check(run: str | Path, data: str | Path, samples: int = 32, seed: int = 0) -> OpenLoopReport:
    """Sample ``samples`` frames of the episodes in ``data`` and compare the run's chunks with theirs."""
    from lima.policy import Policy
    from recorder.dataset import EpisodeDataset, WindowConfig

    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    policy = Policy.load(run)
    c = policy.config
    window = WindowConfig(chunk=c.chunk, future_offsets=(c.chunk,), image_size=c.image_size)
    dataset = EpisodeDataset(data, window)
    missing = [cam for cam in policy.cameras if cam not in dataset.cameras]
    if missing:
        raise ValueError(f"the episodes in {data} lack the cameras {missing} the run was trained on")
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(dataset), size=min(samples, len(dataset)), replace=False)
    pol: dict[str, list[float]] = {p: [] for p in PARTS}
    hold: dict[str, list[float]] = {p: [] for p in PARTS}
    wrists = WristPositions()
    w_pol: dict[str, list[float]] = {s: [] for s in wrists.flange}
    w_hold: dict[str, list[float]] = {s: [] for s in wrists.flange}
    try:
        for i in picks:
            item = dataset[int(i)]
            policy.reset(item["instruction"], seed=int(i))  # the instruction it was trained with
            chunk = policy.act({"images": item["images"], "q": item["state"]})
            recorded, state = np.asarray(item["action"]), np.asarray(item["state"])
            for part, sl in PARTS.items():
                pol[part].append(float(np.abs(chunk[:, sl] - recorded[:, sl]).mean()))
                hold[part].append(float(np.abs(state[None, sl] - recorded[:, sl]).mean()))
            p_rec, p_pol, p_now = (wrists.positions(x) for x in (recorded, chunk, state[None]))
            for side in w_pol:
                w_pol[side].append(100 * float(np.linalg.norm(p_pol[side] - p_rec[side], axis=1).mean()))
                w_hold[side].append(100 * float(np.linalg.norm(p_now[side] - p_rec[side], axis=1).mean()))
    finally:
        policy.close()
        dataset.close()
    return OpenLoopReport(
        samples=len(picks),
        policy_error={p: float(np.mean(v)) for p, v in pol.items()},
        hold_error={p: float(np.mean(v)) for p, v in hold.items()},
        wrist_error_cm={s: float(np.mean(v)) for s, v in w_pol.items()},
        wrist_hold_cm={s: float(np.mean(v)) for s, v in w_hold.items()},
    )
