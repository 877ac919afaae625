"""Rotation helpers for compiled code (numba): quaternion to matrix, and the rotation logarithm.

The Python-facing versions live in ``robots.rotations``; these exist because compiled kernels cannot
call Python functions.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def quat_to_matrix_into(q, R) -> None:
    """R (3x3) = rotation of the quaternion q = (w, x, y, z); q need not be normalized."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)


@numba.njit(cache=True)
def rotation_log_into(R, w) -> float:
    """w (3,) = axis * angle of the rotation R (the vee of log R); returns the angle in [0, pi]."""
    cos = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    theta = math.acos(cos)
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if theta < 1e-6:  # near identity: log R ~ (R - R^T) / 2
        w[0], w[1], w[2] = 0.5 * vx, 0.5 * vy, 0.5 * vz
    elif theta < math.pi - 1e-3:
        k = theta / (2.0 * math.sin(theta))
        w[0], w[1], w[2] = k * vx, k * vy, k * vz
    else:  # near a half turn the skew part vanishes: the axis is the dominant column of (R + I) / 2
        i = 0
        if R[1, 1] > R[i, i]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        a = np.empty(3)
        for r in range(3):
            a[r] = 0.5 * (R[r, i] + (1.0 if r == i else 0.0))
        n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        sign = 1.0 if (a[0] * vx + a[1] * vy + a[2] * vz) >= 0.0 else -1.0
        for r in range(3):
            w[r] = sign * theta * a[r] / n
    return theta
