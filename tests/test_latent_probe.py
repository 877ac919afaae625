"""The latent probe's read-out: exact where the latents encode the positions, none where they do not."""

from __future__ import annotations

import numpy as np

from workflows.latent_probe import ridge_errors


def test_ridge_reads_positions_that_the_latents_hold_and_not_ones_they_do_not():
    rng = np.random.default_rng(0)
    ep = np.repeat(np.arange(20), 10)  # 20 episodes of 10 samples; the last 4 are held out
    y = rng.uniform(-0.1, 0.1, size=(20, 4))[ep]  # positions constant within an episode
    mix = rng.normal(size=(4, 300))
    x_held = y @ mix + 0.01 * rng.normal(size=(len(ep), 300))  # a linear image of the positions
    x_none = rng.normal(size=(len(ep), 300))  # nothing of them
    held = np.array(ridge_errors(x_held, y, ep, [1.0])["1"])
    none = np.array(ridge_errors(x_none, y, ep, [1.0])["1"])
    assert held.shape == (4,)
    assert np.all(held < 0.005), held  # well under 5 mm on positions spread over 20 cm
    assert np.all(none > 0.02), none  # no better than guessing the mean (|U(-0.1, 0.1)| averages 5 cm)
