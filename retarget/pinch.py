"""Fingertip refinement for pinches, on forward kinematics of the robot hand.

Joint-space mapping preserves finger *angles*, not fingertip *contact*: human and robot hands differ,
so an operator's thumb-to-index pinch can leave the robot's fingertips centimetres apart. Refinement
closes such pinches:

- **intent**: with a calibrated profile, the glove's normalized angles of the thumb and a finger are
  compared with the operator's own calibrated thumb-to-that-finger pose; the weight rises from 0 to 1
  as they come within ``intent_radius_out`` .. ``intent_radius_in`` (normalized units). Uncalibrated,
  the robot's own thumb-to-fingertip distance is used instead (``engage_distance`` .. ``full_distance``).
  A fist is not a pinch: its finger flexion is far from the pinch pose.
- **closing**: a few damped least-squares steps on the thumb's and that finger's joints, within the
  joint limits, bring the two fingertip frames to ``contact_distance`` (pads touching); a regularizer
  keeps the joints near the mapped ones, and the result is blended with the mapped joints by the
  intent weight, so entering and leaving a pinch is continuous.

The kinematics are the hand's Pinocchio model read into compiled chains (:mod:`retarget.chain`); the
whole refinement is one compiled call (``refine_pinch``), which the retargeter's frame kernel calls too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import pinocchio as pin

from retarget.box_qp import solve_box_qp
from retarget.chain import KinematicChain, chain_fk, chain_jacobian
from retarget.operator_frame import GLOVE_ANGLE_NAMES, N_GLOVE
from robots.errors import ConfigError
from robots.layout import HAND_SLICES, joint_limits
from robots.sharpa_wave import FINGERS, HAND_JOINTS, Side, fingertip_links, generated_hand
from robots.urdf_io import urdf_string

PINCH_FINGERS = FINGERS[1:]
_GLOVE_IDX = {
    f: np.array([i for i, n in enumerate(GLOVE_ANGLE_NAMES) if n.startswith(("thumb", f))])
    for f in PINCH_FINGERS
}


@dataclass(frozen=True)
class PinchConfig:
    intent_radius_in: float = 0.10  # normalized glove distance to the pinch pose for full weight
    intent_radius_out: float = 0.30  # ... and beyond which the weight is 0
    engage_distance: float = 0.040  # m, uncalibrated: robot tip distance where refinement starts
    full_distance: float = 0.025  # m, uncalibrated: distance at and below which it acts fully
    contact_distance: float = 0.012  # m, tip-frame distance when the pads touch
    iterations: int = 3  # damped least-squares steps when a pinch starts (1 per frame while it lasts)
    damping: float = 1e-5  # DLS damping (m^2)
    regularization: float = 1e-4  # pull toward the mapped joints (m^2/rad^2)
    enabled: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.contact_distance < self.full_distance < self.engage_distance:
            raise ConfigError(
                "need 0 < contact_distance < full_distance < engage_distance, got "
                f"{self.contact_distance}, {self.full_distance}, {self.engage_distance}"
            )
        if not 0 <= self.intent_radius_in < self.intent_radius_out:
            raise ConfigError(f"need 0 <= intent_radius_in < intent_radius_out, got {self.intent_radius_in}")
        if self.iterations < 1:
            raise ConfigError(f"iterations must be >= 1, got {self.iterations}")

    def as_array(self) -> np.ndarray:
        """The numbers in the order ``refine_pinch`` reads them."""
        return np.array([
            self.intent_radius_in, self.intent_radius_out, self.engage_distance, self.full_distance,
            self.contact_distance, self.iterations, self.damping, self.regularization, float(self.enabled),
        ])  # fmt: skip


class HandTips:
    """The five fingertip chains of one hand (thumb first), stacked for the compiled kernels."""

    def __init__(self, side: Side):
        model = pin.buildModelFromXML(urdf_string(generated_hand(side)))
        names = [f"{side}_{n}" for n in HAND_JOINTS]
        chains = [KinematicChain.from_model(model, f, names) for f in fingertip_links(side)]
        n = max(len(c.joints) for c in chains)
        self.n_joints = np.array([len(c.joints) for c in chains], dtype=np.int64)
        self.placements = np.tile(np.eye(4), (5, n, 1, 1))
        self.axes = np.zeros((5, n, 3))
        self.q_index = np.zeros((5, n), dtype=np.int64)
        for k, c in enumerate(chains):
            m = len(c.joints)
            self.placements[k, :m], self.axes[k, :m], self.q_index[k, :m] = c.placements, c.axes, c.q_index
        self.T_joint_tip = np.stack([c.T_joint_frame for c in chains])

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        return self.placements, self.axes, self.q_index, self.n_joints, self.T_joint_tip


class PinchRefiner:
    """Refines one hand's 22 joint targets so intended pinches close fingertip to fingertip."""

    def __init__(
        self, side: Side, config: PinchConfig | None = None, pinch_poses: dict[str, np.ndarray] | None = None
    ):
        self.side, self.config = side, config or PinchConfig()
        self.params = self.config.as_array()
        self.tips = HandTips(side)
        lim = joint_limits()
        self.lower, self.upper = lim.lower[HAND_SLICES[side]], lim.upper[HAND_SLICES[side]]
        self.cols = np.zeros((5, 10), dtype=np.int64)  # per finger: thumb joints, then its own
        self.n_cols = np.zeros(5, dtype=np.int64)
        joints_of = {f: [i for i, n in enumerate(HAND_JOINTS) if n.startswith(f)] for f in FINGERS}
        for k, f in enumerate(PINCH_FINGERS, start=1):
            cols = joints_of["thumb"] + joints_of[f]
            self.cols[k, : len(cols)], self.n_cols[k] = cols, len(cols)
        self.pinch_poses = pinch_poses  # finger -> normalized (20,) glove pose, or None (uncalibrated)
        self.state = np.zeros(23)  # [0]: finger refined last call (0 = none), [1:]: its correction
        self.diag = np.zeros(4)  # finger, weight, gap before, gap after (m)

    @property
    def pinch_poses(self) -> dict[str, np.ndarray] | None:
        return self._pinch_poses

    @pinch_poses.setter
    def pinch_poses(self, poses: dict[str, np.ndarray] | None) -> None:
        self._pinch_poses = poses
        # one row per pinch finger (index..pinky); a finger without a calibrated pose is never intended
        self.pose_matrix = np.zeros((4, N_GLOVE))
        self.pose_mask = np.zeros((4, N_GLOVE))
        for f, v in (poses or {}).items():
            i = PINCH_FINGERS.index(f)
            self.pose_matrix[i], self.pose_mask[i, _GLOVE_IDX[f]] = v, 1.0

    @property
    def last_finger(self) -> str | None:
        """The finger refined in the last call, if any."""
        k = int(self.diag[0])
        return FINGERS[k] if k else None

    @property
    def last_weight(self) -> float:
        return float(self.diag[1])

    @property
    def last_gap(self) -> tuple[float, float]:
        """Thumb-to-finger tip distance before and after the last refinement (m); NaN if none."""
        return (float(self.diag[2]), float(self.diag[3])) if self.diag[0] else (math.nan, math.nan)

    def fingertips(self, q22: np.ndarray) -> np.ndarray:
        """(5, 3) fingertip positions in the hand's flange frame."""
        out = np.empty((5, 3))
        hand_fingertips(*self.tips.arrays, np.asarray(q22, dtype=float), out)
        return out

    def intent(self, normalized_glove: np.ndarray) -> tuple[str | None, float]:
        """(finger, weight) of the calibrated pinch pose nearest to the normalized glove vector."""
        if not self.pinch_poses:
            return None, 0.0
        k, w = pinch_intent(
            self.pose_matrix, self.pose_mask, np.asarray(normalized_glove, float), self.params
        )
        return (FINGERS[k], w) if k else (None, 0.0)

    def __call__(self, q22: np.ndarray, normalized_glove: np.ndarray | None = None) -> np.ndarray:
        out = np.empty(22)
        calibrated = bool(self.pinch_poses) and normalized_glove is not None
        glove = np.asarray(normalized_glove, float) if calibrated else np.zeros(N_GLOVE)
        refine_pinch(
            *self.tips.arrays, self.cols, self.n_cols, self.lower, self.upper, self.params,
            self.pose_matrix, self.pose_mask, calibrated, np.asarray(q22, float), glove,
            self.state, out, self.diag,
        )  # fmt: skip
        return out


@numba.njit(cache=True)
def hand_fingertips(placements, axes, q_index, n_joints, T_joint_tip, q22, out) -> None:
    """out (5, 3) = fingertip positions at hand joints q22."""
    T = np.empty((4, 4))
    for k in range(5):
        n = n_joints[k]
        chain_fk(placements[k, :n], axes[k, :n], q_index[k, :n], T_joint_tip[k], q22, T)
        out[k, 0], out[k, 1], out[k, 2] = T[0, 3], T[1, 3], T[2, 3]


@numba.njit(cache=True)
def pinch_intent(pose_matrix, pose_mask, glove, params) -> tuple[int, float]:
    """(finger 1..4 or 0, weight): the calibrated pinch pose nearest to the normalized glove."""
    best, best_d2 = 0, np.inf
    for i in range(4):
        cnt, d2 = 0.0, 0.0
        for j in range(glove.shape[0]):
            if pose_mask[i, j] > 0.0:
                d = pose_matrix[i, j] - glove[j]
                d2 += d * d
                cnt += 1.0
        if cnt > 0.0 and d2 / cnt < best_d2:
            best, best_d2 = i + 1, d2 / cnt
    if best == 0:
        return 0, 0.0
    r_in, r_out = params[0], params[1]
    w = (r_out - math.sqrt(best_d2)) / (r_out - r_in)
    return (best, min(1.0, w)) if w > 0.0 else (0, 0.0)


@numba.njit(cache=True)
def _tip_gap(placements, axes, q_index, n_joints, T_joint_tip, q22, k, gap) -> float:
    """gap (3,) = tip k - thumb tip; returns its length."""
    tips = np.empty((5, 3))
    hand_fingertips(placements, axes, q_index, n_joints, T_joint_tip, q22, tips)
    for r in range(3):
        gap[r] = tips[k, r] - tips[0, r]
    return math.sqrt(gap[0] * gap[0] + gap[1] * gap[1] + gap[2] * gap[2])


@numba.njit(cache=True)
def _close(placements, axes, q_index, n_joints, T_joint_tip, cols, m, lower, upper, params, q22, k, warm, q):
    """q (22,) = mapped joints with the thumb and finger k moved until their pads touch."""
    contact, iters, damp, reg = params[4], int(params[5]), params[6], params[7]
    for i in range(22):
        q[i] = min(max(q22[i] + warm[i], lower[i]), upper[i])
    T = np.empty((4, 4))
    gap = np.empty(3)
    J22 = np.zeros((3, 22))
    H, g, lo, hi, dq = np.empty((m, m)), np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    for _ in range(iters):
        J22[:] = 0.0
        for c, sign in ((k, 1.0), (0, -1.0)):  # d(tip_k - thumb tip)/dq
            n = n_joints[c]
            J = np.empty((6, n))
            chain_jacobian(placements[c, :n], axes[c, :n], q_index[c, :n], T_joint_tip[c], q, T, J)
            for j in range(n):
                for r in range(3):
                    J22[r, q_index[c, j]] += sign * J[r, j]
        dist = _tip_gap(placements, axes, q_index, n_joints, T_joint_tip, q, k, gap)
        if dist < 1e-9 or abs(dist - contact) < 5e-4:
            break
        s = 1.0 - contact / dist  # err = gap * s drives the gap to the contact distance
        for a in range(m):
            ia = cols[a]
            for b in range(a, m):
                ib = cols[b]
                H[a, b] = H[b, a] = (
                    J22[0, ia] * J22[0, ib] + J22[1, ia] * J22[1, ib] + J22[2, ia] * J22[2, ib]
                )
            H[a, a] += damp + reg
            g[a] = -s * (J22[0, ia] * gap[0] + J22[1, ia] * gap[1] + J22[2, ia] * gap[2]) - reg * (
                q[ia] - q22[ia]
            )
            lo[a], hi[a], dq[a] = lower[ia] - q[ia], upper[ia] - q[ia], 0.0
        solve_box_qp(H, g, lo, hi, dq)
        for a in range(m):
            ia = cols[a]
            q[ia] = min(max(q[ia] + dq[a], lower[ia]), upper[ia])


@numba.njit(cache=True)
def refine_pinch(
    placements, axes, q_index, n_joints, T_joint_tip, cols, n_cols, lower, upper, params,
    pose_matrix, pose_mask, calibrated, q22, glove, state, out, diag,
) -> None:  # fmt: skip
    """out (22,) = q22 refined; state carries the pinch across frames; diag = finger, w, gaps."""
    last = int(state[0])
    state[0] = 0.0
    diag[0], diag[1], diag[2], diag[3] = 0.0, 0.0, np.nan, np.nan
    for i in range(22):
        out[i] = q22[i]
    if params[8] == 0.0:  # disabled
        return
    gap = np.empty(3)
    if calibrated:
        k, w = pinch_intent(pose_matrix, pose_mask, glove, params)  # cheap: decide before kinematics
        if k == 0:
            return
        d0 = _tip_gap(placements, axes, q_index, n_joints, T_joint_tip, q22, k, gap)
    else:
        tips = np.empty((5, 3))
        hand_fingertips(placements, axes, q_index, n_joints, T_joint_tip, q22, tips)
        k, d0 = 0, np.inf
        for f in range(1, 5):
            d = math.sqrt(
                (tips[f, 0] - tips[0, 0]) ** 2
                + (tips[f, 1] - tips[0, 1]) ** 2
                + (tips[f, 2] - tips[0, 2]) ** 2
            )
            if d < d0:
                k, d0 = f, d
        engage, full = params[2], params[3]
        if d0 >= engage:
            return
        w = min(1.0, (engage - d0) / (engage - full))
    # a pinch lasts many frames: start from the last frame's correction, so one step suffices
    warm = last == k
    correction = state[1:] if warm else np.zeros(22)
    p = params.copy()
    if warm:
        p[5] = 1.0
    q = np.empty(22)
    _close(
        placements,
        axes,
        q_index,
        n_joints,
        T_joint_tip,
        cols[k],
        n_cols[k],
        lower,
        upper,
        p,
        q22,
        k,
        correction,
        q,
    )
    for i in range(22):
        state[1 + i] = q[i] - q22[i]
        out[i] = q22[i] + w * (q[i] - q22[i])
    state[0] = float(k)
    diag[0], diag[1], diag[2] = float(k), w, d0
    diag[3] = _tip_gap(placements, axes, q_index, n_joints, T_joint_tip, out, k, gap)
