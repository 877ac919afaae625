"""workflows.temporal_ensemble: the weighted mean of the running chunks' predictions for the current step."""

from __future__ import annotations

import numpy as np
import pytest

from robots.errors import ConfigError
from workflows.temporal_ensemble import TemporalEnsemble


def test_the_first_call_returns_the_chunks_first_action():
    ens = TemporalEnsemble(0.01)
    chunk = np.arange(12.0).reshape(4, 3)
    np.testing.assert_array_equal(ens(chunk), chunk[:1])


def test_overlapping_predictions_for_a_step_are_averaged_with_the_older_weighted_more():
    m = 0.5
    ens = TemporalEnsemble(m)
    a = np.array([[0.0], [10.0], [20.0]])  # issued at step 0: predicts 10 for step 1, 20 for step 2
    b = np.array([[4.0], [8.0], [12.0]])  # issued at step 1: predicts 4 for step 1
    c = np.array([[1.0], [2.0], [3.0]])  # issued at step 2
    ens(a)
    w = np.exp(-m * np.arange(2))
    assert ens(b)[0, 0] == pytest.approx((w @ [10.0, 4.0]) / w.sum())
    w = np.exp(-m * np.arange(3))
    assert ens(c)[0, 0] == pytest.approx((w @ [20.0, 8.0, 1.0]) / w.sum())


def test_a_chunk_that_has_run_out_no_longer_votes():
    ens = TemporalEnsemble(0.0)  # equal weights: the mean of the running chunks
    ens(np.array([[100.0], [100.0]]))  # covers steps 0 and 1 only
    ens(np.array([[0.0], [0.0], [0.0]]))
    assert ens(np.array([[6.0], [6.0]]))[0, 0] == pytest.approx(3.0)  # step 2: the last two chunks
    ens.reset()
    np.testing.assert_array_equal(ens(np.array([[7.0]])), [[7.0]])  # a new trial starts empty


def test_a_negative_weight_favours_the_newest_chunk_without_overflow():
    a, b = np.array([[0.0], [10.0]]), np.array([[4.0], [8.0]])
    ens = TemporalEnsemble(-0.5)
    ens(a)
    w = np.exp(0.5 * np.arange(2))
    assert ens(b)[0, 0] == pytest.approx((w @ [10.0, 4.0]) / w.sum())  # closer to b's 4 than the mean
    steep = TemporalEnsemble(-1000.0)  # exp(1000) overflows; normalized, it is the newest chunk alone
    steep(a)
    assert steep(b)[0, 0] == pytest.approx(4.0)


def test_bad_weights_and_chunks_are_named():
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ConfigError, match="m must be a finite number"):
            TemporalEnsemble(bad)
    with pytest.raises(ConfigError, match=r"\(K, D\) chunk"):
        TemporalEnsemble()(np.zeros(3))
