"""A small box-constrained quadratic program, compiled: min 1/2 x'Hx - g'x subject to lo <= x <= hi.

The IK steps (arm and pinch) are such problems: a damped least-squares objective over a handful of
joints, with joint limits and the per-step velocity limit as bounds. For so few variables a primal
active-set method is exact and fast: it starts from a feasible point, walks toward the minimizer with
the active bounds held, adds the bound that blocks the walk, and releases a bound whose multiplier
has the wrong sign, until the KKT conditions hold. ``H`` must be symmetric positive definite (the
damping term guarantees it).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _solve_free(H, g, x, state, xs) -> bool:  # noqa: C901  (the compiled active-set loop, kept whole as the solver it implements)
    """xs = minimizer over the free variables (state == 0) with the others held at x. Cholesky."""
    n = H.shape[0]
    free = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        if state[i] == 0:
            free[m] = i
            m += 1
        xs[i] = x[i]
    if m == 0:
        return True
    L = np.zeros((m, m))
    b = np.empty(m)
    for a in range(m):
        i = free[a]
        r = g[i]
        for j in range(n):
            if state[j] != 0:
                r -= H[i, j] * x[j]
        b[a] = r
        for c in range(a + 1):
            L[a, c] = H[i, free[c]]
    for a in range(m):  # in-place Cholesky of the free block
        for c in range(a + 1):
            s = L[a, c]
            for k in range(c):
                s -= L[a, k] * L[c, k]
            if a == c:
                if s <= 0.0:
                    return False
                L[a, a] = np.sqrt(s)
            else:
                L[a, c] = s / L[c, c]
    for a in range(m):  # forward, then back substitution
        s = b[a]
        for k in range(a):
            s -= L[a, k] * b[k]
        b[a] = s / L[a, a]
    for a in range(m - 1, -1, -1):
        s = b[a]
        for k in range(a + 1, m):
            s -= L[k, a] * b[k]
        b[a] = s / L[a, a]
    for a in range(m):
        xs[free[a]] = b[a]
    return True


@numba.njit(cache=True)
def solve_box_qp(H, g, lo, hi, x) -> int:  # noqa: C901  (the compiled active-set loop, kept whole as the solver it implements)
    """Solve in place into ``x`` (any start; it is clipped into the box first).

    Returns the number of active-set iterations, or -1 if ``H`` is not positive definite on the free
    variables (``x`` is then left feasible, at the last iterate).
    """
    n = H.shape[0]
    state = np.zeros(n, dtype=np.int64)  # 0 free, -1 at lo, +1 at hi
    for i in range(n):
        if x[i] <= lo[i]:
            x[i], state[i] = lo[i], -1
        elif x[i] >= hi[i]:
            x[i], state[i] = hi[i], 1
    xs = np.empty(n)
    for it in range(4 * n + 8):
        if not _solve_free(H, g, x, state, xs):
            return -1
        alpha, block = 1.0, -1  # longest feasible step toward xs
        for i in range(n):
            if state[i] != 0:
                continue
            d = xs[i] - x[i]
            if d < 0.0 and xs[i] < lo[i]:
                a = (lo[i] - x[i]) / d
                if a < alpha:
                    alpha, block = a, i
            elif d > 0.0 and xs[i] > hi[i]:
                a = (hi[i] - x[i]) / d
                if a < alpha:
                    alpha, block = a, i
        for i in range(n):
            if state[i] == 0:
                x[i] += alpha * (xs[i] - x[i])
        if block >= 0:
            if xs[block] < lo[block]:
                x[block], state[block] = lo[block], -1
            else:
                x[block], state[block] = hi[block], 1
            continue
        # at the minimizer of this face: release the bound with the most wrong-signed multiplier
        worst, release = 1e-12, -1
        for i in range(n):
            if state[i] == 0:
                continue
            grad = -g[i]
            for j in range(n):
                grad += H[i, j] * x[j]
            wrong = -grad if state[i] < 0 else grad  # at lo the gradient must be >= 0, at hi <= 0
            if wrong > worst:
                worst, release = wrong, i
        if release < 0:
            return it + 1
        state[release] = 0
    return 4 * n + 8
