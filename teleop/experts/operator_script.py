"""What a scripted operator does with its hands: wrist waypoints and glove shapes, played as a human would.

An expert plans in the *robot's* terms (where the wrist should be, how closed the hand should be) because
that is what it can reason about from the scene; this module turns those plans into what a person
wearing trackers and gloves would produce, so they go through ``retarget/`` exactly like a human's:

- :class:`ClutchMap` inverts the retargeter's clutch: a wanted robot wrist pose becomes the tracker pose
  (in tracking space, through the calibration profile's alignment and motion scale) relative to where
  the operator's tracker was when they engaged;
- :class:`GloveMap` turns a normalized hand shape (0 = flat, 1 = fist per glove angle, the calibration's
  own scale) into the glove's ergonomics angles in degrees; ``glove_for_joints`` finds the glove shape
  whose mapping best reproduces wanted hand joints;
- :class:`SideScript` holds one side's waypoints and samples them with minimum-jerk timing;
- :class:`Disturbances` adds what real operators do: tremor, a reaction delay, noisy glove readings.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from retarget.hand_map import SPREAD_INDICES, build_map
from retarget.operator_frame import N_GLOVE
from retarget.profile import CalibrationProfile
from robots.errors import ConfigError
from robots.rotations import matrix_to_quat, quat_slerp, quat_to_matrix
from robots.sharpa_wave import Side


@dataclass(frozen=True)
class Disturbances:
    """Human-like imperfections layered on a scripted operator (all zero: a perfectly steady operator)."""

    tremor_m: float = 0.0  # amplitude of wrist tremor per axis, m (physiological tremor: about 0.5-1 mm)
    tremor_hz: float = 9.0  # its frequency, Hz
    delay_s: float = 0.0  # the operator's motion lags the plan by this much, s
    glove_noise_deg: float = 0.0  # per-angle glove noise (std), deg
    regrasp_prob: float = 0.0  # chance that a grasp is released and made again (experts use it)
    # std of the error in where the operator puts the hand for a grasp or a carry, per horizontal axis,
    # m; the Stack Cup expert looks again and corrects what it sees (a missed grasp, a cup off the other's
    # axis). A steady script grasps every cup at the same spot of the hand, so a policy trained on it has
    # never seen a grasp even 1 cm off, nor a correction above the target. The other experts ignore it:
    # they combine and pour from where the hand is, not from where the part sits in it (assemble_package
    # with it: 7 of 12 seeds)
    aim_m: float = 0.0
    # the operator's speed varies between episodes: every waypoint duration of an episode is scaled by
    # one factor drawn from [1 - pace, 1 + pace]
    pace: float = 0.0
    # chance that the operator lowers a cup into another with its axis off the other's, by a distance
    # drawn from [loose_lower_m / 3, loose_lower_m] in a random direction (the Stack Cup expert moves
    # there after its aim correction), and lets go where the walls meet: tapered cups centre themselves
    # once released, and a person feels the contact rather than aligning to a millimetre. An expert
    # that always aligns to 4 mm shows a policy only deep nests at release, so a policy a few millimetres
    # off (its cup caught on the wall 1-2 cm higher) never sees that state end in letting go (the Stack
    # Cup expert uses it; the others ignore it)
    loose_lower_prob: float = 0.0
    loose_lower_m: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.tremor_m <= 0.01:
            raise ConfigError(f"tremor_m must be in [0, 0.01] m, got {self.tremor_m}")
        if not self.tremor_hz > 0:
            raise ConfigError(f"tremor_hz must be > 0, got {self.tremor_hz}")
        if not 0 <= self.delay_s <= 1:
            raise ConfigError(f"delay_s must be in [0, 1] s, got {self.delay_s}")
        if not 0 <= self.glove_noise_deg <= 10:
            raise ConfigError(f"glove_noise_deg must be in [0, 10], got {self.glove_noise_deg}")
        if not 0 <= self.regrasp_prob <= 1:
            raise ConfigError(f"regrasp_prob must be in [0, 1], got {self.regrasp_prob}")
        if not 0 <= self.aim_m <= 0.03:
            raise ConfigError(f"aim_m must be in [0, 0.03] m, got {self.aim_m}")
        if not 0 <= self.pace <= 0.5:
            raise ConfigError(f"pace must be in [0, 0.5], got {self.pace}")
        if not 0 <= self.loose_lower_prob <= 1:
            raise ConfigError(f"loose_lower_prob must be in [0, 1], got {self.loose_lower_prob}")
        if not 0 <= self.loose_lower_m <= 0.015:
            raise ConfigError(f"loose_lower_m must be in [0, 0.015] m, got {self.loose_lower_m}")

    @classmethod
    def human(cls) -> Disturbances:
        """A plausible, slightly imperfect operator."""
        return cls(
            tremor_m=0.0008, delay_s=0.12, glove_noise_deg=1.0, regrasp_prob=0.2, aim_m=0.01, pace=0.15
        )

    @classmethod
    def human_loose(cls) -> Disturbances:
        """The human-like operator who, half the time, lowers a cup up to 8 mm off the other's axis and
        lets go where it catches."""
        return dataclasses.replace(cls.human(), loose_lower_prob=0.5, loose_lower_m=0.008)

    @classmethod
    def named(cls, name: str) -> Disturbances | None:
        """The preset a command line names; ``none`` is no disturbance."""
        presets = {"none": None, "human": cls.human, "human-loose": cls.human_loose}
        if name not in presets:
            raise ConfigError(f"unknown disturbances {name!r}; choose one of {', '.join(presets)}")
        make = presets[name]
        return None if make is None else make()


class ClutchMap:
    """Robot wrist pose wanted -> tracker pose to send, the inverse of the retargeter's clutch mapping.

    The retargeter anchors at engagement: the robot wrist pose then (``T_base_wrist0``) and the aligned
    tracker pose then. While engaged, ``p_target = p_wrist0 + s (p_op - p_op0)`` and
    ``R_target = R_op R_op0^T R_wrist0`` (all in the rig frame, ``op = R_rig_tracking * tracker``).
    """

    def __init__(
        self,
        profile: CalibrationProfile,
        T_base_wrist0: dict[Side, np.ndarray],
        T_tracking_tracker0: dict[Side, np.ndarray],
    ):
        self.R = np.asarray(profile.R_rig_tracking, dtype=float)
        self.scale = float(profile.motion_scale)
        self.T_base_wrist0 = {s: np.asarray(T, dtype=float) for s, T in T_base_wrist0.items()}
        self.T_tracking_tracker0 = {s: np.asarray(T, dtype=float) for s, T in T_tracking_tracker0.items()}

    def tracker_pose(self, side: Side, T_base_wrist: np.ndarray) -> np.ndarray:
        """(7,) tracker pose in tracking space (xyz, wxyz) that puts the robot wrist at ``T_base_wrist``."""
        W0, T0 = self.T_base_wrist0[side], self.T_tracking_tracker0[side]
        p_rig_op0, R_rig_op0 = self.R @ T0[:3, 3], self.R @ T0[:3, :3]
        p_rig_op = p_rig_op0 + (T_base_wrist[:3, 3] - W0[:3, 3]) / self.scale
        R_rig_op = T_base_wrist[:3, :3] @ W0[:3, :3].T @ R_rig_op0
        return np.concatenate([self.R.T @ p_rig_op, matrix_to_quat(self.R.T @ R_rig_op)])


class GloveMap:
    """Normalized hand shapes <-> the glove angles (deg) of one operator's hand, via their calibration."""

    def __init__(self, profile: CalibrationProfile, side: Side):
        cal = profile.hands[side]
        self.open, self.span = cal.open.copy(), cal.closed - cal.open
        self.M, self.base = build_map(side)
        self.lo = np.zeros(N_GLOVE)
        self.lo[SPREAD_INDICES] = -1.0

    def degrees(self, shape: np.ndarray) -> np.ndarray:
        """(20,) glove angles in degrees for a normalized shape (0 flat .. 1 fist; spread -1..1)."""
        return np.rad2deg(self.open + np.clip(shape, self.lo, 1.0) * self.span)

    def shape_for_joints(self, q_hand: np.ndarray) -> np.ndarray:
        """The normalized glove shape whose joint mapping is closest to the wanted 22 hand joints."""
        shape, *_ = np.linalg.lstsq(self.M, np.asarray(q_hand, dtype=float) - self.base, rcond=None)
        return np.clip(shape, self.lo, 1.0)


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling on [0, 1]: zero velocity and acceleration at both ends."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class SideScript:
    """One side's plan: a start, then waypoints (wrist pose, hand shape) reached after given durations."""

    def __init__(self, T_base_wrist: np.ndarray, hand: np.ndarray, t0: float = 0.0, time_scale: float = 1.0):
        """``time_scale`` multiplies every duration given to :meth:`add` (an operator's pace)."""
        if not time_scale > 0:
            raise ConfigError(f"time_scale must be > 0, got {time_scale}")
        self.time_scale = time_scale
        self._knots: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = [
            (t0, np.asarray(T_base_wrist[:3, 3], float), matrix_to_quat(T_base_wrist[:3, :3]), hand.copy())
        ]

    @property
    def end_time(self) -> float:
        return self._knots[-1][0]

    @property
    def last(self) -> tuple[np.ndarray, np.ndarray]:
        """(T_base_wrist, hand shape) at the end of the plan."""
        _, p, q, h = self._knots[-1]
        return _transform(p, q), h.copy()

    def add(
        self, duration: float, T_base_wrist: np.ndarray | None = None, hand: np.ndarray | None = None
    ) -> None:
        """Move to ``T_base_wrist`` (None: stay) with ``hand`` (None: keep) over ``duration`` seconds
        (times ``time_scale``)."""
        if not duration > 0:
            raise ConfigError(f"waypoint duration must be > 0 s, got {duration}")
        duration *= self.time_scale
        t, p, q, h = self._knots[-1]
        if T_base_wrist is not None:
            p, q = np.asarray(T_base_wrist[:3, 3], float), matrix_to_quat(T_base_wrist[:3, :3])
        if hand is not None:
            h = np.asarray(hand, float).copy()
        self._knots.append((t + duration, p, q, h))

    def restart_at(self, t: float) -> None:
        """Continue the plan from time ``t`` (the last waypoint is held until then)."""
        if t > self.end_time:
            _, p, q, h = self._knots[-1]
            self._knots = [(t, p, q, h)]

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(T_base_wrist 4x4, hand shape (20,)) at time ``t``."""
        k = self._knots
        if t <= k[0][0]:
            return _transform(k[0][1], k[0][2]), k[0][3].copy()
        for i in range(1, len(k)):
            if t <= k[i][0]:
                (ta, pa, qa, ha), (tb, pb, qb, hb) = k[i - 1], k[i]
                s = min_jerk((t - ta) / (tb - ta))
                return _transform(pa + s * (pb - pa), quat_slerp(qa, qb, s)), ha + s * (hb - ha)
        return _transform(k[-1][1], k[-1][2]), k[-1][3].copy()


def tremor(t: float, side: Side, amplitude: float, hz: float) -> np.ndarray:
    """A smooth, non-periodic-looking 3D tremor (sum of incommensurate sines), m."""
    if amplitude == 0:
        return np.zeros(3)
    phase = 0.0 if side == "left" else 1.3
    w = 2 * math.pi * hz
    return amplitude * np.array(
        [
            math.sin(w * t + phase) * 0.7 + 0.3 * math.sin(1.618 * w * t),
            math.sin(1.1 * w * t + 2 * phase) * 0.7 + 0.3 * math.sin(2.414 * w * t + 0.5),
            math.sin(0.9 * w * t + 3 * phase) * 0.7 + 0.3 * math.sin(1.732 * w * t + 1.0),
        ]
    )


def _transform(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(q)
    T[:3, 3] = p
    return T
