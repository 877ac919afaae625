"""benchmarks.release_at_catch: where a trial's red cup caught on the blue cup's wall."""

from __future__ import annotations

import numpy as np

from benchmarks.release_at_catch import catch_step

H = 0.085  # cup height


def _trial(offset_m: float, lowest_above_rim: float) -> tuple[np.ndarray, np.ndarray]:
    """A red cup lifted over the rim, brought over the blue one, lowered to ``lowest_above_rim`` below
    it and lifted back out, at 30 steps a second."""
    z = np.concatenate([
        np.zeros(10),
        np.linspace(0.0, H + 0.04, 20),  # lifted
        np.full(20, H + 0.04),  # carried over
        np.linspace(H + 0.04, H + lowest_above_rim, 20),  # lowered in
        np.linspace(H + lowest_above_rim, H + 0.02, 20),  # pulled back up
    ])  # fmt: skip
    x = np.concatenate([np.full(30, 0.2), np.linspace(0.2, offset_m, 20), np.full(40, offset_m)])
    red = np.stack([x, np.zeros_like(x), z], axis=1)
    return red, np.zeros_like(red)


def test_the_catch_is_the_deepest_point_after_sinking_in_near_the_axis():
    red, blue = _trial(0.006, -0.015)
    k = catch_step(red, blue, H, near_cm=1.5, fps=30.0)
    assert k == 69  # the bottom of the lowering
    assert abs(red[k, 2] - H + 0.015) < 1e-12


def test_no_catch_off_the_axis_or_without_a_lift():
    red, blue = _trial(0.03, -0.015)  # lowered 3 cm off the axis: beside the cup, not in it
    assert catch_step(red, blue, H, near_cm=1.5, fps=30.0) is None
    flat = np.zeros((50, 3))
    assert catch_step(flat, flat.copy(), H, near_cm=1.5, fps=30.0) is None  # never lifted
