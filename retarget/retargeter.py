"""``Retargeter``: one OperatorFrame in, one full 56-vector command plus diagnostics out.

Per side, every frame:
1. the wrist and glove samples pass the sample guard (:mod:`retarget.input_guard`; else that part holds);
2. they are smoothed by One-Euro filters (their added lag is reported);
3. the wrist maps through the clutch: while engaged, the tracker's motion since the moment of
   engagement, turned into the rig frame by the calibration profile and scaled, moves the robot's wrist
   from where it was at that moment; released, or after any hold, the next engagement re-anchors;
4. the arm's IK step (joint and velocity limits, posture; :mod:`retarget.wrist_ik`), warm-started from
   the last command;
5. the glove maps to the 22 hand joints, then fingertip refinement closes intended pinches;
6. every joint is clamped to its limits and to the per-step change limit.

The steps run as one compiled call (:mod:`retarget.frame_kernel`); this class owns the state and the
configuration that call works on, and turns its codes into readable diagnostics.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import numba
import numpy as np

from retarget.frame_kernel import CONFIG_FLOAT, CONFIG_INT, DISENGAGED, N_DIAG, pack_config, retarget_frame
from retarget.hand_map import HandRetargeter
from retarget.input_guard import REASONS, GuardConfig, GuardState, SampleGuard
from retarget.one_euro import OneEuroConfig, OneEuroFilter
from retarget.operator_frame import SIDES, OperatorFrame, OperatorFrameError
from retarget.pinch import FINGERS, PinchConfig, PinchRefiner
from retarget.profile import CalibrationProfile
from retarget.wrist_ik import WristIK, WristIKConfig
from robots.errors import ConfigError
from robots.layout import DIM, as_vector, joint_limits
from robots.rig_description import RigDescription

_ARM_REASONS = (*REASONS, "disengaged")  # by the kernel's arm code (DISENGAGED is the last)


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
            raise ConfigError(f"fps must be > 0, got {self.fps}")
        if not 0 < self.velocity_scale <= 1:
            raise ConfigError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")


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
    T_base_target: np.ndarray | None = None  # (4, 4) wrist target given to the IK, if the arm moved


@dataclass
class RetargetResult:
    """One frame's command, with its diagnostics. ``sides`` is built on first read: a live loop needs
    only the hold flags every tick, and building the per-side objects every frame cost about 20 us of a
    cold frame's 200 (measured in the recording loop, ``benchmarks/bench_retarget.py``)."""

    command: np.ndarray  # (56,) joint targets within limits and per-step change limits
    filter_lag_s: float  # largest One-Euro lag among the filters this frame
    compute_s: float  # time spent in step()
    arm_holding: bool  # an arm held this frame (a guard's reason, a malformed frame, or disengaged)
    hand_holding: bool
    codes: np.ndarray = field(repr=False)  # (2, N_DIAG) the kernel's diagnostics, left then right
    wrist_targets: np.ndarray = field(repr=False)  # (2, 4, 4) wrist targets given to the IK
    malformed: str = ""  # why the frame was refused ("" = it was not)

    @property
    def holding(self) -> bool:
        return self.arm_holding or self.hand_holding

    @cached_property
    def sides(self) -> dict[str, SideDiagnostics]:
        if self.malformed:
            why = f"malformed: {self.malformed}"
            return {s: SideDiagnostics(arm_hold=why, hand_hold=why) for s in SIDES}
        sides = {}
        for i, s in enumerate(SIDES):
            arm, hand, pos, rot, clamped, limited, finger, before, after = self.codes[i].tolist()
            d = SideDiagnostics(ik_position_error=pos, ik_rotation_error=rot, clamped=int(clamped),
                                rate_limited=int(limited))  # fmt: skip
            if arm:
                d.arm_hold = _ARM_REASONS[int(arm)]
            else:
                d.T_base_target = self.wrist_targets[i].copy()
            if hand:
                d.hand_hold = REASONS[int(hand)]
            if finger:
                d.pinch_finger, d.pinch_gap = FINGERS[int(finger)], (before, after)
            sides[s] = d
        return sides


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
        if ik_cfg.solver != "dls":
            raise ConfigError(
                f"the retargeter's per-frame path runs the compiled 'dls' IK, got solver={ik_cfg.solver!r} "
                "(PlaCo is available through retarget.wrist_ik.WristIK)"
            )
        self.ik = {s: WristIK(s, description, ik_cfg) for s in SIDES}
        self.hands = {s: HandRetargeter(s, self.profile.hands[s]) for s in SIDES}
        self.pinch = {s: PinchRefiner(s, self.config.pinch) for s in SIDES}
        # kernel state: the guards' last samples (a row per side), the filters, clutch anchors and pinch
        # carry-over; the components keep theirs in these arrays, which the compiled kernel updates
        self._wg_last, self._wg_t = np.zeros((2, 7)), np.zeros((2, 2), dtype=np.int64)
        self._gg_last, self._gg_t = np.zeros((2, 20)), np.zeros((2, 2), dtype=np.int64)
        guard = self.config.guard
        self.wrist_guard = {s: SampleGuard("wrist", guard, GuardState(self._wg_last[i], self._wg_t[i]))
                            for i, s in enumerate(SIDES)}  # fmt: skip
        self.glove_guard = {s: SampleGuard("glove", guard, GuardState(self._gg_last[i], self._gg_t[i]))
                            for i, s in enumerate(SIDES)}  # fmt: skip
        # one filter per kind over both sides (a NaN channel = that side has no sample: it restarts)
        self.wrist_filter = OneEuroFilter(self.config.wrist_filter, channels=14)  # 2 x 7, left then right
        self.glove_filter = OneEuroFilter(self.config.glove_filter, channels=40)  # 2 x 20
        lim = joint_limits()
        self.lower, self.upper = lim.lower, lim.upper
        self.max_step = lim.velocity * self.config.velocity_scale * self.period
        self.command = np.zeros(DIM)
        self.counts = {"frames": 0, "malformed": 0, "arm_holds": 0, "hand_holds": 0}
        self._anchors, self._anchored = np.zeros((2, 2, 4, 4)), np.zeros(2, dtype=np.int64)
        self._pinch_state = np.zeros((2, 23))
        for i, s in enumerate(SIDES):  # the pinch refiners carry over in the kernel's rows
            self.pinch[s].state = self._pinch_state[i]
        self._x_in, self._i_in = np.zeros(54), np.zeros(14, dtype=np.int64)
        self._diag, self._meta, self._targets = np.zeros((2, N_DIAG)), np.zeros(1), np.zeros((2, 4, 4))
        self._build_static()
        self._t_origin_ns: int | None = None
        # load the compiled kernel now (tens of ms from numba's cache), not on the first live frame
        self.step(OperatorFrame(t_ns=0), now_ns=0)
        self.reset(np.zeros(DIM).clip(self.lower, self.upper))
        self.counts = dict.fromkeys(self.counts, 0)
        for g in (*self.wrist_guard.values(), *self.glove_guard.values()):
            g.counts = dict.fromkeys(g.counts, 0)

    def _build_static(self) -> None:
        """The configuration arrays the kernel reads (rebuilt when the profile changes)."""
        ik = [self.ik[s] for s in SIDES]
        h = [self.hands[s] for s in SIDES]
        p = [self.pinch[s] for s in SIDES]
        for s in SIDES:  # calibrated pinch poses, normalized with each hand's own ranges
            poses = self.profile.pinch_poses
            self.pinch[s].pinch_poses = (
                None if not poses else {f: self.hands[s].normalize(v) for f, v in poses.items()}
            )
        M = np.zeros((44, 40))  # both glove maps as one block-diagonal map
        M[:22, :20], M[22:, 20:] = h[0].M, h[1].M
        tips = [r.tips for r in p]
        arrays = {
            "guard_p": self.config.guard.as_array(),
            "wf_p": self.wrist_filter.params,
            "gf_p": self.glove_filter.params,
            "R_rig_tracking": self.profile.R_rig_tracking,
            "arm_placements": np.stack([k.chain.placements for k in ik]),
            "arm_axes": np.stack([k.chain.axes for k in ik]),
            "arm_qidx": np.stack([k.chain.q_index for k in ik]),
            "arm_T_jf": np.stack([k.chain.T_joint_frame for k in ik]),
            "T_base_armbase": np.stack([k.T_base_armbase for k in ik]),
            "T_armbase_base": np.stack([k.T_armbase_base for k in ik]),
            "arm_home": np.stack([k.home for k in ik]),
            "arm_lo": np.stack([k.lower for k in ik]),
            "arm_hi": np.stack([k.upper for k in ik]),
            "arm_step_max": np.stack([k.step_max for k in ik]),
            "ik_weights": ik[0].weights,
            "M": M,
            "base": np.concatenate([x.base for x in h]),
            "glove_open": np.concatenate([x.open for x in h]),
            "glove_span": np.concatenate([x.span for x in h]),
            "glove_lo": np.concatenate([x.lo for x in h]),
            "tip_placements": np.stack([t.placements for t in tips]),
            "tip_axes": np.stack([t.axes for t in tips]),
            "tip_qidx": np.stack([t.q_index for t in tips]),
            "tip_n": np.stack([t.n_joints for t in tips]),
            "tip_T": np.stack([t.T_joint_tip for t in tips]),
            "pinch_cols": p[0].cols,
            "pinch_ncols": p[0].n_cols,
            "pinch_p": p[0].params,
            "pose_matrix": np.stack([r.pose_matrix for r in p]),
            "pose_mask": np.stack([r.pose_mask for r in p]),
            "calibrated": np.array([int(bool(r.pinch_poses)) for r in p]),
            "lower": self.lower,
            "upper": self.upper,
            "max_step": self.max_step,
        }
        self._static = (
            *pack_config(arrays, CONFIG_FLOAT, np.float64),
            *pack_config(arrays, CONFIG_INT, np.int64),
            float(self.profile.motion_scale),
            int(ik[0].config.iterations),
        )
        self._state = (
            self.command, self._wg_last, self._wg_t, self._gg_last, self._gg_t,
            *self.wrist_filter.state, *self.glove_filter.state,
            self._anchors, self._anchored, self._pinch_state,
        )  # fmt: skip
        self._bind_kernel()

    def _bind_kernel(self) -> None:
        """Resolve the compiled kernel for these arrays' types once and call it directly from then on.

        Why: numba's dispatcher types every argument on every call to find that same overload; over the
        kernel's 28 arguments that cost about 20 us of a cold frame's 200 in the recording loop
        (``benchmarks/bench_retarget.py``). Safe because every argument ``step`` passes keeps the type
        it has here: the state and input buffers are allocated once, ``t_s`` and ``rate_scale`` are
        floats, the output a new float64 (56,) array; a new profile rebuilds the configuration and
        comes through here again.
        """
        args = (
            self._x_in, self._i_in, 0.0, 1.0, *self._state, *self._static, np.empty(DIM), self._diag,
            self._meta, self._targets,
        )  # fmt: skip
        self._kernel = retarget_frame.compile(tuple(numba.typeof(a) for a in args))

    def reset(self, q_current: np.ndarray) -> None:
        """Start from the robot's current joints (the first command equals them)."""
        self.command[:] = np.clip(as_vector(q_current, "current joints"), self.lower, self.upper)
        self._anchored[:] = 0
        self._wg_t[:] = (-1, 0)
        self._gg_t[:] = (-1, 0)
        self._pinch_state[:] = 0.0
        self.wrist_filter.reset()
        self.glove_filter.reset()
        self._t_origin_ns = None  # filters run on time since the first frame: exact dt

    def set_profile(self, profile: CalibrationProfile) -> None:
        self.profile = profile
        for s in SIDES:
            self.hands[s].set_calibration(profile.hands[s])
        self._anchored[:] = 0
        self._build_static()

    def step(
        self, frame: OperatorFrame, now_ns: int | None = None, dt_s: float | None = None
    ) -> RetargetResult:
        """One frame. ``dt_s``: time since the previous command when frames come faster than ``fps``
        (sample-driven retargeting); the per-step change limits shrink in proportion, so the joints'
        speed limits hold however often this is called. None: one nominal period."""
        t0 = time.perf_counter()
        now_ns = time.monotonic_ns() if now_ns is None else now_ns
        self.counts["frames"] += 1
        try:
            frame.validate()
        except OperatorFrameError as exc:
            self.counts["malformed"] += 1
            self.counts["arm_holds"] += 2
            self.counts["hand_holds"] += 2
            codes, targets = np.zeros((2, N_DIAG)), np.zeros((2, 4, 4))
            return RetargetResult(
                self.command.copy(), 0.0, time.perf_counter() - t0, True, True, codes, targets, str(exc)
            )
        if self._t_origin_ns is None:
            self._t_origin_ns = now_ns
        # seconds since the first frame: absolute monotonic seconds (1e4 s and more) would round each dt
        # differently run to run, and the same operator input would not give the same commands
        t_s = (now_ns - self._t_origin_ns) * 1e-9
        x_in, i_in = self._x_in, self._i_in
        x_in[:] = np.nan
        for i, s in enumerate(SIDES):
            pose, glove = frame.wrist_pose.get(s), frame.glove.get(s)
            i_in[i], i_in[2 + i] = frame.wrist_t_ns.get(s, 0), frame.glove_t_ns.get(s, 0)
            i_in[4 + i], i_in[6 + i] = pose is not None, bool(frame.wrist_valid.get(s, False))
            i_in[8 + i], i_in[10 + i] = glove is not None, bool(frame.glove_valid.get(s, False))
            if pose is not None:
                x_in[7 * i : 7 * i + 7] = pose
            if glove is not None:
                x_in[14 + 20 * i : 34 + 20 * i] = glove
        i_in[12], i_in[13] = bool(frame.engaged), now_ns
        out, diag = np.empty(DIM), self._diag
        rate_scale = 1.0 if dt_s is None else min(1.0, max(0.0, dt_s / self.period))
        self._kernel(
            x_in, i_in, t_s, rate_scale, *self._state, *self._static, out, diag, self._meta, self._targets
        )
        arm_holding, hand_holding = self._count_holds(diag)
        codes, targets = diag.copy(), self._targets.copy()
        return RetargetResult(
            out, float(self._meta[0]), time.perf_counter() - t0, arm_holding, hand_holding, codes, targets
        )

    def _count_holds(self, diag: np.ndarray) -> tuple[bool, bool]:
        """Count this frame's holds (per side, and per guard reason); return whether an arm, a hand held."""
        arm_any = hand_any = False
        for i, (arm, hand) in enumerate(diag[:, :2].tolist()):
            s = SIDES[i]
            if arm:
                arm_any = True
                self.counts["arm_holds"] += 1
                if arm != DISENGAGED:
                    self.wrist_guard[s].counts[REASONS[int(arm)]] += 1
            if hand:
                hand_any = True
                self.counts["hand_holds"] += 1
                self.glove_guard[s].counts[REASONS[int(hand)]] += 1
        return arm_any, hand_any
