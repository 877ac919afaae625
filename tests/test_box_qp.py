"""The box-constrained QP: its answer satisfies the KKT conditions, inside the box."""

from __future__ import annotations

import numpy as np

from retarget.box_qp import solve_box_qp


def _kkt_violation(H, g, lo, hi, x) -> float:
    grad = H @ x - g
    worst = max(float(np.max(lo - x)), float(np.max(x - hi)), 0.0)  # outside the box
    for i in range(len(x)):
        if x[i] <= lo[i] + 1e-12:
            worst = max(worst, -grad[i])  # at the lower bound the gradient must point up
        elif x[i] >= hi[i] - 1e-12:
            worst = max(worst, grad[i])
        else:
            worst = max(worst, abs(grad[i]))  # free: stationary
    return worst


def test_random_problems_meet_the_kkt_conditions():
    rng = np.random.default_rng(1)
    active = 0
    for _ in range(500):
        n = int(rng.integers(1, 12))
        A = rng.normal(size=(n + 2, n))
        H, g = A.T @ A + 1e-3 * np.eye(n), 3.0 * rng.normal(size=n)
        lo, hi = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        x = rng.uniform(-2, 2, n)  # any start, even outside the box
        assert solve_box_qp(H, g, lo, hi, x) > 0
        assert _kkt_violation(H, g, lo, hi, x) < 1e-8
        active += int(np.any((x <= lo) | (x >= hi)))
    assert active > 100  # the bounds did bite in many of them


def test_an_interior_minimizer_is_the_unconstrained_solution():
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    g = np.array([0.1, -0.2])
    x = np.zeros(2)
    solve_box_qp(H, g, np.full(2, -10.0), np.full(2, 10.0), x)
    np.testing.assert_allclose(x, np.linalg.solve(H, g), atol=1e-14)


def test_a_matrix_that_is_not_positive_definite_is_reported():
    H = np.array([[1.0, 0.0], [0.0, -1.0]])
    x = np.zeros(2)
    assert solve_box_qp(H, np.ones(2), np.full(2, -1.0), np.full(2, 1.0), x) == -1
    assert np.all(np.abs(x) <= 1.0)
