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

from robots.errors import ConfigError
from robots.layout import LEFT_ARM, LEFT_HAND, RIGHT_ARM, RIGHT_HAND
from robots.wrist_positions import WristPositions

PARTS = {"left_arm": LEFT_ARM, "right_arm": RIGHT_ARM, "left_hand": LEFT_HAND, "right_hand": RIGHT_HAND}


@dataclass
class OpenLoopReport:
    samples: int
    policy_error: dict[str, float]  # part -> mean |chunk - recorded chunk|, rad
    hold_error: dict[str, float]  # part -> mean |current state - recorded chunk|, rad
    # arm side -> mean distance between the wrist sites of the chunk and the recorded chunk, cm
    wrist_error_cm: dict[str, float] = field(default_factory=dict)
    wrist_hold_cm: dict[str, float] = field(default_factory=dict)  # the same for holding still
    # LiMA at run time refines from an intent computed on an older frame (8-31 steps old): the same
    # errors with the intent computed ``age`` steps before the frame, age -> {part or wrist: error}
    aged: dict[int, dict[str, float]] = field(default_factory=dict)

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
            ages = sorted(self.aged)
            head = "".join(f" intent {a} steps old (cm) |" for a in ages)
            lines += [
                "",
                f"| wrist | policy (cm) |{head} hold still (cm) |",
                "|---|---|" + "---|" * len(ages) + "---|",
            ]
            for side, cm in self.wrist_error_cm.items():
                aged = "".join(f" {self.aged[a][f'{side}_wrist_cm']:.2f} |" for a in ages)
                lines.append(f"| {side} | {cm:.2f} |{aged} {self.wrist_hold_cm[side]:.2f} |")
        return "\n".join(lines)


@dataclass
class _Stamped:
    """An observation with a simulated time stamp, so the policy measures its intent's age."""

    images: dict
    q: np.ndarray
    sim_time: float
    qd: np.ndarray | None = None  # the measured joint velocities, for a policy that takes them


def _older_frame(dataset, cameras, e: int, t: int, fps: float) -> _Stamped:
    """Frame ``t`` of episode ``e`` as the runtime saw it then: its views, state and velocities."""
    ep = dataset.episodes[e]
    velocity = ep.get("velocity")
    return _Stamped({c: dataset.view(e, c, t) for c in cameras}, ep["state"][t], t / fps,
                    None if velocity is None else velocity[t])  # fmt: skip


def open_loop_check(
    run: str | Path, data: str | Path, samples: int = 32, seed: int = 0, intent_ages: tuple[int, ...] = (16,)
) -> OpenLoopReport:
    """Sample ``samples`` frames of the episodes in ``data`` and compare the run's chunks with theirs.

    For a LiMA run the chunk is computed with a fresh intent (the Dreamer on that frame) and, for each
    of ``intent_ages``, as the asynchronous runtime computes it: the intent from the frame that many
    steps earlier (the first frame at most), then the Refiner on this frame with that cached intent."""
    from lima.policy import load_policy
    from recorder.dataset import EpisodeDataset, WindowConfig

    if samples < 1:
        raise ConfigError(f"samples must be >= 1, got {samples}")
    policy = load_policy(run)
    c = policy.config
    window = WindowConfig(chunk=c.chunk, future_offsets=(c.chunk,), image_size=c.image_size)
    dataset = EpisodeDataset(data, window)
    missing = [cam for cam in policy.cameras if cam not in dataset.cameras]
    if missing:
        raise ConfigError(f"the episodes in {data} lack the cameras {missing} the run was trained on")
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(dataset), size=min(samples, len(dataset)), replace=False)
    # only LiMA has an intent to age, and only its asynchronous runtime hands one over
    runtime = getattr(policy, "runtime", None)
    ages = [a for a in intent_ages if a > 0] if runtime is not None and runtime.delta_t > 1 else []
    fps = float(dataset.episodes[0]["fps"])
    aged: dict[int, dict[str, list[float]]] = {a: {} for a in ages}
    pol: dict[str, list[float]] = {p: [] for p in PARTS}
    hold: dict[str, list[float]] = {p: [] for p in PARTS}
    wrists = WristPositions()
    w_pol: dict[str, list[float]] = {s: [] for s in wrists.site}
    w_hold: dict[str, list[float]] = {s: [] for s in wrists.site}
    try:
        for i in picks:
            item = dataset[int(i)]
            policy.reset(item["instruction"], seed=int(i))  # the instruction it was trained with
            obs = {"images": item["images"], "q": item["state"]}
            if "velocity" in item:  # the measured joint velocities, for a policy that takes them
                obs["qd"] = item["velocity"]
            chunk = policy.act(obs)
            recorded, state = np.asarray(item["action"]), np.asarray(item["state"])
            for part, sl in PARTS.items():
                pol[part].append(float(np.abs(chunk[:, sl] - recorded[:, sl]).mean()))
                hold[part].append(float(np.abs(state[None, sl] - recorded[:, sl]).mean()))
            p_rec, p_pol, p_now = (wrists.positions(x) for x in (recorded, chunk, state[None]))
            for side in w_pol:
                w_pol[side].append(100 * float(np.linalg.norm(p_pol[side] - p_rec[side], axis=1).mean()))
                w_hold[side].append(100 * float(np.linalg.norm(p_now[side] - p_rec[side], axis=1).mean()))
            for age in ages:
                e, t = dataset.index[int(i)]
                t_old = max(0, t - age)
                policy.reset(item["instruction"], seed=int(i))
                policy.act(_older_frame(dataset, policy.cameras, e, t_old, fps))  # the Dreamer's; cached
                late = policy.act(_Stamped(item["images"], state, t / fps, obs.get("qd")))  # the Refiner
                p_late = wrists.positions(late)
                for side in w_pol:
                    dist = 100 * float(np.linalg.norm(p_late[side] - p_rec[side], axis=1).mean())
                    aged[age].setdefault(f"{side}_wrist_cm", []).append(dist)
    finally:
        policy.close()
        dataset.close()
    return OpenLoopReport(
        samples=len(picks),
        policy_error={p: float(np.mean(v)) for p, v in pol.items()},
        hold_error={p: float(np.mean(v)) for p, v in hold.items()},
        wrist_error_cm={s: float(np.mean(v)) for s, v in w_pol.items()},
        wrist_hold_cm={s: float(np.mean(v)) for s, v in w_hold.items()},
        aged={a: {k: float(np.mean(v)) for k, v in d.items()} for a, d in aged.items()},
    )
