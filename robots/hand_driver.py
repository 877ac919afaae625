"""The interface of a real hand: 22 joint positions in SharpaWave controller order, in and out.

Two drivers implement it: the vendor SDK (:mod:`robots.sharpa_hand`) and MIT-mode CAN actuators
(:mod:`robots.can_hand`). Both report faults as :class:`HandFault` so the rig can hold and say why.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from robots.errors import ConfigError

N_HAND = 22


@dataclass(frozen=True)
class HandFault:
    """A fault a hand driver reported."""

    code: int  # the device's own fault code
    message: str  # its description (the SDK's, where it has one)
    joint: str | None = None  # the joint or motor concerned, when known


class HandDriver(abc.ABC):
    side: str

    @abc.abstractmethod
    def start(self) -> HandDriver:
        """Connect and switch to position mode."""

    @abc.abstractmethod
    def command(self, q: np.ndarray) -> None:
        """22 joint-position targets (rad, within the joint limits)."""

    @abc.abstractmethod
    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, qd): 22 measured positions (rad) and velocities (rad/s)."""

    @abc.abstractmethod
    def faults(self) -> list[HandFault]:
        """Faults present now (empty when healthy)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device. Safe to call twice."""


def check_hand_vector(q, what: str) -> np.ndarray:
    arr = np.asarray(q, dtype=float)
    if arr.shape != (N_HAND,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what} must be {N_HAND} finite values, got shape {arr.shape}")
    return arr
