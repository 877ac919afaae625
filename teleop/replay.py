"""Play an episode's recorded actions back on the simulated rig and measure how closely states follow."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from recorder import schema
from recorder.episode_file import load_episode
from recorder.errors import EpisodeFormatError
from robots.layout import ARMS, HANDS
from robots.sim_rig import SimRig, SimRigConfig


@dataclass
class ReplayReport:
    frames: int
    arm_error_max_rad: float  # max |replayed - recorded| joint position over the arms
    hand_error_max_rad: float
    arm_error_mean_rad: float
    hand_error_mean_rad: float
    success: bool
    stages: dict[str, bool]

    def format(self) -> str:
        return (
            f"replayed {self.frames} frames: arm joints within {self.arm_error_max_rad:.2e} rad "
            f"(mean {self.arm_error_mean_rad:.2e}), hand joints within {self.hand_error_max_rad:.2e} rad "
            f"(mean {self.hand_error_mean_rad:.2e}); success={self.success}, stages={self.stages}"
        )


def replay_episode(path: str | Path, render: bool = False) -> ReplayReport:
    ep = load_episode(path, images=False, aligned=False)  # every stored command, in the order sent
    attrs = ep["attrs"]
    seed = int(attrs.get("seed", -1))
    if seed < 0:
        raise EpisodeFormatError(f"{path}: no simulation seed recorded (was it recorded on the real rig?)")
    rig_info = json.loads(attrs.get("rig", "{}") or "{}")
    size = tuple(rig_info.get("image_size", (224, 224)))
    task = str(attrs["task"]) if attrs["task"] != "none" else None
    with SimRig(SimRigConfig(fps=float(attrs["fps"]), task=task, render=render, image_size=size)) as rig:  # type: ignore[arg-type]
        states = [rig.reset(seed).q]
        noise = ep.get(schema.COMMAND_NOISE)  # DART: what was sent is the label plus its noise
        for k, action in enumerate(ep["action"]):
            rig.command(action if noise is None else action + noise[k])
            rig.step()
            states.append(rig.observe().q)
        # version 2: state[t] was measured before action[t] was sent (the reset is state 0); version 1:
        # after it (recorder.schema.label_shift)
        replayed = np.array(states[1:] if schema.label_shift(ep["schema_version"]) else states[:-1])
        err = np.abs(replayed - ep["state"])
        return ReplayReport(
            frames=len(replayed),
            arm_error_max_rad=float(err[:, ARMS].max()),
            hand_error_max_rad=float(err[:, HANDS].max()),
            arm_error_mean_rad=float(err[:, ARMS].mean()),
            hand_error_mean_rad=float(err[:, HANDS].mean()),
            success=rig.tracker.success,
            stages=dict(rig.tracker.reached),
        )
