"""DART-style noise on the commands a demonstrator sends (Laskey et al., 2017), labels kept clean.

Behaviour cloning learns only the states the demonstrator visited; a policy that drifts off them has
never seen how to come back. DART records demonstrations with the *executed* command perturbed: the
rig is pushed a little off the demonstrator's path, the demonstrator (here the scripted expert through
the retargeter) keeps steering for its goal from where the rig really is, and the recorded label is
the demonstrator's own command, which now includes the correction back. The noise is an
Ornstein-Uhlenbeck process per joint (a stationary std and a correlation time), so it moves the arm
off the path for a fraction of a second rather than jittering it, and it is recorded per frame
(``/frames/command_noise``): what was sent is ``action[t] + command_noise[t]``, before the rig's own
limits and rate limits.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from robots.errors import ConfigError
from robots.layout import ARMS, DIM, HANDS

__all__ = ["CommandNoise", "CommandNoiseProcess"]


@dataclass(frozen=True)
class CommandNoise:
    arm_rad: float = 0.02  # stationary std on each arm joint (0.02 rad: about 8 mm at the wrist)
    hand_rad: float = 0.0  # on each hand joint
    tau_s: float = 0.5  # correlation time

    def __post_init__(self) -> None:
        if self.arm_rad < 0 or self.hand_rad < 0:
            raise ConfigError(f"CommandNoise stds must be >= 0, got {self.arm_rad}, {self.hand_rad}")
        if not self.tau_s > 0:
            raise ConfigError(f"CommandNoise.tau_s must be > 0, got {self.tau_s}")

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


class CommandNoiseProcess:
    """One episode's noise: ``sample()`` once per control tick gives the (56,) offset for that tick."""

    def __init__(self, config: CommandNoise, fps: float, seed: int):
        if not fps > 0:
            raise ConfigError(f"fps must be > 0, got {fps}")
        self.config = config
        self.std = np.zeros(DIM)
        self.std[ARMS] = config.arm_rad
        self.std[HANDS] = config.hand_rad
        self.a = math.exp(-1.0 / (fps * config.tau_s))  # per-tick decay
        self.rng = np.random.default_rng(seed)
        self.x = self.std * self.rng.standard_normal(DIM)  # started in the stationary distribution

    def sample(self) -> np.ndarray:
        x = self.x.copy()
        self.x = self.a * self.x + math.sqrt(1 - self.a**2) * self.std * self.rng.standard_normal(DIM)
        return x
