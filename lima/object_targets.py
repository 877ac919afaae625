"""What an object read-out is trained to place.

The read-out (``object_aux`` of the regression head and of LiMA's chunk Refiner) is a supervised path
from the views to where the task objects are. Placing a cup is closing the offset between the hand and
the target, in the frame it is closed in, and that offset is a nonlinear function of the joint state
(forward kinematics) that a head reading q would have to learn. With the objects' true positions
handed to an MLP, adding the right wrist's offsets to them as inputs lifted Stack Cup from 5% to 37.5%
(benchmarks/results/privileged_state_stack_cup.md). With ``object_offsets`` the read-out places each
object relative to the right wrist too (world axes), so the head gets those offsets from its views (the
right wrist camera sees exactly them) and needs no kinematics at run time; the targets' wrist comes
from forward kinematics of the recorded state.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["add_wrist_offsets", "readout_targets", "taught_objects"]


def readout_targets(objects: np.ndarray, state: np.ndarray, wrists=None) -> np.ndarray:
    """(N, 3 n) recorded object positions -> the read-out's targets: the same, and with ``wrists`` (a
    :class:`robots.wrist_positions.WristPositions`) each object minus the right wrist of ``state``
    (N, 56) beside them, (N, 6 n). Metres, world axes."""
    objects = np.asarray(objects, dtype=np.float32)
    if wrists is None:
        return objects
    if len(state) != len(objects):
        raise ValueError(f"{len(state)} states for {len(objects)} object rows")
    wrist = wrists.positions(state)["right"].astype(np.float32)  # (N, 3)
    n = objects.shape[1] // 3
    offsets = objects - np.tile(wrist, (1, n))  # (N, 3 n)
    return np.concatenate([objects, offsets], axis=1)


def add_wrist_offsets(dataset) -> None:
    """Replace each episode's in-memory ``objects`` (what a batch's ``objects`` holds) with
    :func:`readout_targets` with the right wrist's offsets; the episode files are not touched."""
    from robots.wrist_positions import WristPositions

    wrists = WristPositions()
    for ep in dataset.episodes:
        if ep.get("objects") is not None:
            ep["objects"] = readout_targets(ep["objects"], ep["state"], wrists)


def taught_objects(recorded: torch.Tensor, std: float, generator: torch.Generator | None) -> torch.Tensor:
    """What teacher forcing (``object_teacher``) hands a read-out's reader in training: the recorded
    targets (B, D) in metres with Gaussian noise of ``std`` metres, so that it learns to act on a placing
    about as good as the read-out's, not on an exact one."""
    noise = torch.randn(recorded.shape, generator=generator, device=recorded.device)
    return recorded + std * noise
