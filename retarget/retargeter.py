"""``Retargeter``: one OperatorFrame in, one full 56-vector command plus diagnostics out.

Per side, every frame:
1. the wrist and glove samples pass :class:`~retarget.input_guard.SampleGuard` (else that part holds);
2. they are smoothed by One-Euro filters (their added lag is reported);
3. the wrist maps through the clutch: while engaged, the tracker's motion since the moment of
   engagement, turned into the rig frame by the calibration profile and scaled, moves the robot's wrist
   from where it was at that moment; released, or after any hold, the next engagement re-anchors;
4. PlaCo solves the arm (joint and velocity limits, posture), warm-started from the last command;
5. the glove maps to the 22 hand joints, then fingertip refinement closes intended pinches;
6. every joint is clamped to its limits and to the per-step change limit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from retarget.hand_map import HandRetargeter
from retarget.input_guard import GuardConfig, SampleGuard
from retarget.one_euro import OneEuroConfig, OneEuroFilter
from retarget.operator_frame import SIDES, OperatorFrame, OperatorFrameError
from retarget.pinch import PinchConfig, PinchRefiner
from retarget.profile import CalibrationProfile
from retarget.wrist_ik import WristIK, WristIKConfig
from robots.layout import ARM_SLICES, DIM, HAND_SLICES, as_vector, joint_limits
from robots.rig_description import RigDescription
from robots.rotations import quat_to_matrix


@dataclass(frozen=True)
class RetargetConfig:
    fps: float = 30.0  # rate at which step() is called, Hz
    wrist_filter: OneEuroConfig = field(default_factory=OneEuroConfig)  # on wrist position and quaternion
    glove_filter: OneEuroConfig = field(default_factory=lambda: OneEuroConfig(min_cutoff=1.5, beta=3.0))
    guard: GuardConfig = field(default_factory=GuardConfig)
    ik: WristIKConfig | None = None  # None: derived from fps
    pinch: PinchConfig = field(default_factory=PinchConfig)
    velocity_scale: float = 1.0  # per-step change limit as a fraction of the rated joint velocities

    def __post_init__(self) -> None:
        if not self.fps > 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        if not 0 < self.velocity_scale <= 1:
            raise ValueError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")


@dataclass
class SideDiagnostics:
    arm_hold: str = ""  # why the arm held this frame ("" = it moved), e.g. "stale", "disengaged"
    hand_hold: str = ""
    ik_position_error: float = 0.0  # m, wrist target vs reached after this frame's solve
    ik_rotation_error: float = 0.0  # rad
    clamped: int = 0  # joints clamped to limits this frame
    rate_limited: int = 0  # joints held back by the per-step change limit this frame
    pinch_finger: str | None = None  # finger refined toward the thumb this frame
    pinch_gap: tuple[float, float] = (float("nan"), float("nan"))  # tip distance before, after (m)


@dataclass
class RetargetResult:
    command: np.ndarray  # (56,) joint targets within limits and per-step change limits
    sides: dict[str, SideDiagnostics]
    filter_lag_s: float  # largest One-Euro lag among the filters this frame
    compute_s: float  # time spent in step()

    @property
    def holding(self) -> bool:
        return any(d.arm_hold or d.hand_hold for d in self.sides.values())


class Retargeter:
    """Operator frames -> 56-vector commands for the rig."""

    def __init__(
        self,
        profile: CalibrationProfile | None = None,
        config: RetargetConfig | None = None,
        description: RigDescription | None = None,
    ):
        self.config = config or RetargetConfig()
        self.profile = profile or CalibrationProfile.default()
        self.period = 1.0 / self.config.fps
        ik_cfg = self.config.ik or WristIKConfig(dt=self.period)
        self.ik = {s: WristIK(s, description, ik_cfg) for s in SIDES}
        self.hands = {s: HandRetargeter(s, self.profile.hands[s]) for s in SIDES}
        self.pinch = {s: PinchRefiner(s, self.config.pinch) for s in SIDES}
        self._set_pinch_poses(self.profile)
        self.wrist_guard = {s: SampleGuard("wrist", self.config.guard) for s in SIDES}
        self.glove_guard = {s: SampleGuard("glove", self.config.guard) for s in SIDES}
        # one filter per kind over both sides (a NaN channel = that side has no sample: it restarts)
        self.wrist_filter = OneEuroFilter(self.config.wrist_filter)  # 2 x 7 channels, left then right
        self.glove_filter = OneEuroFilter(self.config.glove_filter)  # 2 x 20 channels
        lim = joint_limits()
        self.lower, self.upper = lim.lower, lim.upper
        self.max_step = lim.velocity * self.config.velocity_scale * self.period
        self._anchor: dict[str, tuple[np.ndarray, np.ndarray] | None] = dict.fromkeys(SIDES)
        self._side_idx = {s: np.r_[ARM_SLICES[s], HAND_SLICES[s]] for s in SIDES}
        self._fuse_hands()
        self._R_identity = bool(np.array_equal(self.profile.R_rig_tracking, np.eye(3)))
        self.command = np.zeros(DIM)
        self._t_origin_ns = None
        self.counts = {"frames": 0, "malformed": 0, "arm_holds": 0, "hand_holds": 0}

    def _fuse_hands(self) -> None:
        """Both hands' glove maps as one block-diagonal map (one matrix product per frame)."""
        h = [self.hands[s] for s in SIDES]
        self._M = np.zeros((44, 40))
        self._M[:22, :20], self._M[22:, 20:] = h[0].M, h[1].M
        self._base = np.concatenate([h[0].base, h[1].base])
        self._open = np.concatenate([h[0].open, h[1].open])
        self._span = np.concatenate([h[0].span, h[1].span])
        self._nlo = np.concatenate([h[0]._lo, h[1]._lo])
        self._hlo, self._hhi = self.lower[12:], self.upper[12:]

    def reset(self, q_current: np.ndarray) -> None:
        """Start from the robot's current joints (the first command equals them)."""
        self.command = np.clip(as_vector(q_current, "current joints"), self.lower, self.upper)
        for s in SIDES:
            self._anchor[s] = None
            self.wrist_guard[s].reset()
            self.glove_guard[s].reset()
        self.wrist_filter.reset()
        self.glove_filter.reset()
        self._t_origin_ns: int | None = None  # filters run on time since the first frame: exact dt

    def set_profile(self, profile: CalibrationProfile) -> None:
        self.profile = profile
        self._R_identity = bool(np.array_equal(profile.R_rig_tracking, np.eye(3)))
        for s in SIDES:
            self.hands[s].set_calibration(profile.hands[s])
            self._anchor[s] = None
        self._fuse_hands()
        self._set_pinch_poses(profile)

    def _set_pinch_poses(self, profile: CalibrationProfile) -> None:
        """Calibrated pinch poses, normalized with each hand's own ranges."""
        for s in SIDES:
            poses = profile.pinch_poses
            self.pinch[s].pinch_poses = (
                None if not poses else {f: self.hands[s].normalize(v) for f, v in poses.items()}
            )

    def step(self, frame: OperatorFrame, now_ns: int | None = None) -> RetargetResult:
        t0 = time.perf_counter()
        now_ns = time.monotonic_ns() if now_ns is None else now_ns
        self.counts["frames"] += 1
        diags = {s: SideDiagnostics() for s in SIDES}
        try:
            frame.validate()
        except OperatorFrameError as exc:
            self.counts["malformed"] += 1
            for d in diags.values():
                d.arm_hold = d.hand_hold = f"malformed: {exc}"
            self.counts["arm_holds"] += 2
            self.counts["hand_holds"] += 2
            return RetargetResult(self.command.copy(), diags, 0.0, time.perf_counter() - t0)
        target = self.command.copy()
        if self._t_origin_ns is None:
            self._t_origin_ns = now_ns
        # seconds since the first frame: absolute monotonic seconds (1e4 s and more) would round each dt
        # differently run to run, and the same operator input would not give the same commands
        t_s = (now_ns - self._t_origin_ns) * 1e-9
        # --- wrists: guard each side, filter both at once, then clutch mapping and IK per side ---
        wrist_in = np.full(14, np.nan)
        accepted = []
        for i, s in enumerate(SIDES):
            pose, why = self.wrist_guard[s].check(
                frame.wrist_pose[s], frame.wrist_valid[s], frame.wrist_t_ns[s], now_ns
            )
            if pose is not None and not frame.engaged:
                pose, why = None, "disengaged"
            if pose is None:
                diags[s].arm_hold = why
                self._anchor[s] = None  # re-anchor on the next good, engaged sample
                self.counts["arm_holds"] += 1
                continue
            last = self.wrist_filter._x
            if last is not None and last[7 * i + 3] == last[7 * i + 3]:  # keep the quaternion sign continuous
                if float(last[7 * i + 3 : 7 * i + 7] @ pose[3:]) < 0:
                    pose[3:] = -pose[3:]
            wrist_in[7 * i : 7 * i + 7] = pose
            accepted.append((i, s))
        if accepted:
            wrist = self.wrist_filter(wrist_in, t_s)
            for i, s in accepted:
                d, arm = diags[s], ARM_SLICES[s]
                pose = wrist[7 * i : 7 * i + 7]
                T_rig_op = self._aligned(pose)
                if self._anchor[s] is None:
                    self._anchor[s] = (T_rig_op, self.ik[s].fk(self.command[arm]))
                T_rig_op0, T_base_wrist0 = self._anchor[s]  # type: ignore[misc]
                T_target = np.empty((4, 4))
                T_target[3] = (0.0, 0.0, 0.0, 1.0)
                T_target[:3, 3] = T_base_wrist0[:3, 3] + self.profile.motion_scale * (
                    T_rig_op[:3, 3] - T_rig_op0[:3, 3]
                )
                T_target[:3, :3] = T_rig_op[:3, :3] @ (T_rig_op0[:3, :3].T @ T_base_wrist0[:3, :3])
                target[arm], d.ik_position_error, d.ik_rotation_error = self.ik[s].solve(
                    T_target, self.command[arm]
                )
        else:
            self.wrist_filter.reset()
        # --- hands: guard each side, filter and map both at once, then pinch refinement per side ---
        glove_in = np.full(40, np.nan)
        have = []
        for i, s in enumerate(SIDES):
            angles, why = self.glove_guard[s].check(
                frame.glove[s], frame.glove_valid[s], frame.glove_t_ns[s], now_ns
            )
            if angles is None:
                diags[s].hand_hold = why
                self.counts["hand_holds"] += 1
            else:
                glove_in[20 * i : 20 * i + 20] = angles
                have.append((i, s))
        if have:
            angles = self.glove_filter(glove_in, t_s)
            normalized = ((angles - self._open) / self._span).clip(self._nlo, 1.0)
            both = normalized if len(have) == 2 else np.nan_to_num(normalized)  # a held side maps nothing
            q_hands = (self._base + self._M @ both).clip(self._hlo, self._hhi)
            for i, s in have:
                n = normalized[20 * i : 20 * i + 20]
                q = self.pinch[s](q_hands[22 * i : 22 * i + 22], n)
                diags[s].pinch_finger, diags[s].pinch_gap = self.pinch[s].last_finger, self.pinch[s].last_gap
                target[HAND_SLICES[s]] = q
        else:
            self.glove_filter.reset()
        lag = max(self.wrist_filter.lag_s if accepted else 0.0, self.glove_filter.lag_s if have else 0.0)
        # --- limits and per-step change limit on everything ---
        clipped = target.clip(self.lower, self.upper)
        step = (clipped - self.command).clip(-self.max_step, self.max_step)
        out = self.command + step
        was_clamped, was_limited = clipped != target, out != clipped
        for flags, attr in ((was_clamped, "clamped"), (was_limited, "rate_limited")):
            if flags.any():  # usually nothing is: count per side only then
                for s in SIDES:
                    setattr(diags[s], attr, int(flags[ARM_SLICES[s]].sum() + flags[HAND_SLICES[s]].sum()))
        self.command = out
        return RetargetResult(out.copy(), diags, lag, time.perf_counter() - t0)

    def _aligned(self, pose: np.ndarray) -> np.ndarray:
        """The operator's wrist pose turned into the rig frame (4x4)."""
        T = np.empty((4, 4))
        T[:3, :3] = quat_to_matrix(pose[3:])
        T[:3, 3] = pose[:3]
        T[3] = (0.0, 0.0, 0.0, 1.0)
        if self._R_identity:
            return T
        R = self.profile.R_rig_tracking
        T[:3] = R @ T[:3]
        return T
