"""The object read-out's targets: the recorded positions and, with offsets, each object relative to the
right wrist that forward kinematics of the recorded state puts it at."""

from __future__ import annotations

import numpy as np
import pytest

from lima.object_targets import readout_targets
from robots.layout import JOINT_NAMES
from robots.wrist_positions import WristPositions


@pytest.fixture(scope="module")
def wrists():
    return WristPositions()


def _states(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.normal(0, 0.2, (n, len(JOINT_NAMES)))


def test_without_offsets_the_targets_are_the_recorded_positions():
    objects = np.arange(12, dtype=np.float32).reshape(2, 6)
    np.testing.assert_array_equal(readout_targets(objects, _states(2)), objects)


def test_offsets_are_each_object_minus_the_right_wrist(wrists):
    states = _states(4)
    objects = np.random.default_rng(1).normal(0, 0.3, (4, 6)).astype(np.float32)
    got = readout_targets(objects, states, wrists)
    assert got.shape == (4, 12)
    np.testing.assert_array_equal(got[:, :6], objects)
    right = wrists.positions(states)["right"]
    for i in range(2):  # red, then blue
        np.testing.assert_allclose(got[:, 6 + 3 * i : 9 + 3 * i], objects[:, 3 * i : 3 * i + 3] - right,
                                   atol=1e-6)  # fmt: skip


def test_the_wrist_moves_with_the_arm_and_not_with_the_other_arm(wrists):
    from robots.layout import LEFT_ARM, RIGHT_ARM

    q = np.zeros(len(JOINT_NAMES))
    moved_right, moved_left = q.copy(), q.copy()
    moved_right[RIGHT_ARM.start] += 0.3  # the right shoulder pan
    moved_left[LEFT_ARM.start] += 0.3
    pos = wrists.positions(np.stack([q, moved_right, moved_left]))
    assert np.linalg.norm(pos["right"][1] - pos["right"][0]) > 0.05
    np.testing.assert_allclose(pos["right"][2], pos["right"][0], atol=1e-9)


def test_mismatched_rows_and_bad_shapes_are_named(wrists):
    with pytest.raises(ValueError, match="3 states for 2 object rows"):
        readout_targets(np.zeros((2, 6)), _states(3), wrists)
    with pytest.raises(ValueError, match=r"must be \(K, 56\)"):
        wrists.positions(np.zeros((2, 55)))
