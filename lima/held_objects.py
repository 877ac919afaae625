"""Objects a policy keeps where it first saw them: for objects that stay put until the task places
something on them, as Stack Cup's blue cup does.

An object read-out (``object_aux``: the regression head's, the chunk Refiner's) places the task objects
from the current views at every call. Once the carried cup is over the blue one, the cup and the hand
hide the blue cup from the cameras and the read-out's placing of it drifts: in closed loop its error
while the red cup was lifted averaged 1.8 cm (2-3.7 cm in a trial traced frame by frame, 0.1-0.3 cm
before), and P2 allows 1.5 cm (``benchmarks/results/readout_oracle_stack_cup.md``). Such an object's
first placing in a trial, made while nothing covers it, is then the better estimate. Its offsets to the
right wrist (``object_offsets``) follow the wrist by forward kinematics of the measured q. Measured on
Stack Cup, holding the blue cup did not lift a head trained on its own read-out beyond noise (7/20
against 6/20), and lifted one taught on the recorded positions (``object_teacher``) from 4/20 to 11/20
(``readout_oracle_teacher_stack_cup.md``). Which objects stay put is the task's to say, so nothing holds
by default.

The positions handed to a model are in the read-out's layout (metres), NaN where the read-out's own
placing stands (:func:`merge_placed`).
"""

from __future__ import annotations

import threading

import numpy as np
import torch

from lima.object_targets import readout_targets
from robots.errors import ConfigError

__all__ = ["HeldObjects", "ReadoutHolds", "merge_placed", "readout_layout"]


def merge_placed(read: torch.Tensor, objects: torch.Tensor | None, mean, std) -> torch.Tensor:
    """The read-out's normalized placing (B, D) with ``objects`` (B, D, metres) in its place wherever
    they are not NaN."""
    if objects is None:
        return read
    if objects.shape != read.shape:
        raise ConfigError(f"objects of shape {tuple(objects.shape)} for a read-out of {tuple(read.shape)}")
    given = (objects.to(read.dtype) - mean) / std
    return torch.where(torch.isnan(given), read, given)


_PER_THREAD = threading.local()


def shared_wrists():
    """This thread's :class:`robots.wrist_positions.WristPositions`: building one parses the rig's model
    (about 0.7 s here) and its kinematics then take 0.15 ms, so a policy handed positions at every call
    must not build one per call; one per thread, because its ``MjData`` is written on every call."""
    wrists = getattr(_PER_THREAD, "wrists", None)
    if wrists is None:
        from robots.wrist_positions import WristPositions

        wrists = _PER_THREAD.wrists = WristPositions()
    return wrists


def readout_layout(
    positions: np.ndarray, q: np.ndarray, object_dims: int, offsets: bool, wrists=None
) -> np.ndarray:
    """(1, object_dims): the objects' positions (3 n,) metres as a read-out places them; with
    ``offsets`` each object's offset to the right wrist of ``q`` (by ``wrists``' kinematics) beside them."""
    if not object_dims:
        raise ConfigError("this model has no object read-out to hand positions to (object_aux = 0)")
    positions = np.asarray(positions, dtype=np.float32).reshape(1, -1)
    wants = object_dims // (2 if offsets else 1)
    if positions.shape[1] != wants:
        raise ConfigError(
            f"the model reads {wants // 3} objects' positions ({wants} values), got {positions.shape[1]}"
        )
    if offsets and wrists is None:
        wrists = shared_wrists()
    return readout_targets(positions, np.asarray(q, np.float32).reshape(1, -1), wrists if offsets else None)


class HeldObjects:
    """Which objects are held (indices in the recorded order) and where this trial first placed them."""

    def __init__(self, hold: tuple[int, ...], object_dims: int, offsets: bool):
        self.offsets = offsets
        self.object_dims = object_dims
        self.count = object_dims // (6 if offsets else 3)
        bad = [i for i in hold if not 0 <= i < self.count]
        if hold and not object_dims:
            raise ConfigError("held objects need a model with an object read-out (object_aux > 0)")
        if bad:
            raise ConfigError(
                f"held objects {bad} name no object: the read-out places {self.count} (0..{self.count - 1})"
            )
        self.hold = tuple(hold)
        self.positions: np.ndarray | None = None  # (3 n,) metres: the trial's first placing

    def __bool__(self) -> bool:
        return bool(self.hold)

    def reset(self) -> None:
        self.positions = None

    def remember(self, read: np.ndarray) -> None:
        """The read-out's placing (object_dims,) metres at the trial's first call."""
        self.positions = np.asarray(read, dtype=np.float32)[: 3 * self.count].copy()

    def layout(self, q: np.ndarray) -> np.ndarray:
        """(1, object_dims) metres: the held objects where they were first placed (their offsets to the
        wrist of ``q``), NaN for the rest."""
        if self.positions is None:
            raise ConfigError("no placing remembered yet this trial (remember the first read-out)")
        full = readout_layout(self.positions, q, self.object_dims, self.offsets)[0]
        out = np.full_like(full, np.nan)
        n = self.count
        for i in self.hold:
            for start in (0, 3 * n) if self.offsets else (0,):
                out[start + 3 * i : start + 3 * i + 3] = full[start + 3 * i : start + 3 * i + 3]
        return out[None]


class ReadoutHolds:
    """What a policy with an object read-out offers besides acting (both :class:`~lima.policy.Policy`
    and :class:`~lima.policy_regression.RegressionPolicy`): ``hold_objects``, and with ``keep_readout``
    the read-out's placing of the last call in ``last_readout`` (metres). Needs ``self.config``."""

    config: object

    def _init_readout(self) -> None:
        self.held = HeldObjects((), self.config.object_dims, self.config.object_offsets)
        self.keep_readout = False
        self.last_readout: np.ndarray | None = None

    @property
    def hold_objects(self) -> tuple[int, ...]:
        """Objects (indices in the recorded order) whose first read-out of a trial is kept for it."""
        return self.held.hold

    @hold_objects.setter
    def hold_objects(self, hold) -> None:
        self.held = HeldObjects(tuple(hold), self.config.object_dims, self.config.object_offsets)
