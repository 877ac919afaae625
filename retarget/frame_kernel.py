"""The retargeter's per-frame path as one compiled call: guards, filters, clutch, arm IK, hands, limits.

Why one call: done step by step from Python, a frame costs about a hundred small numpy operations and
a dozen library calls, each paying microseconds of interpreter and binding overhead, several times
the arithmetic itself. Here the same steps run compiled, calling the very kernels the component
classes use (``check_sample``, ``one_euro_update``, ``arm_ik_step``, ``refine_pinch``), so there is
one implementation of each and the classes stay the readable, tested description of it.

Layout of the arrays (both sides, left first): wrist inputs ``x_in[0:14]`` (2 x xyz wxyz, tracking
space), glove inputs ``x_in[14:54]`` (2 x 20 rad); ``i_in`` = wrist times (2), glove times (2),
wrist present (2), wrist valid (2), glove present (2), glove valid (2), engaged, now (ns).
``diag[side]`` = arm code, hand code, IK position error, IK orientation error, clamped, rate limited,
pinch finger, gap before, gap after; ``meta_out`` = (filter lag s,); ``wrist_targets[side]`` = the
wrist target (4x4, rig base frame) the IK was given, where the arm moved this frame.

The configuration (limits, chains, maps: fixed until the profile changes) comes packed into one float
and one int buffer (:func:`pack_config`, names in ``CONFIG_FLOAT`` / ``CONFIG_INT``) and is unpacked into
views at the kernel's start. Why: numba unboxes every array argument on every call, and with the
configuration passed array by array (58 arguments) that cost about 25 us of a cold frame in the
recording loop; two buffers cost two unboxings.
"""

from __future__ import annotations

import numba
import numpy as np

from retarget.chain import chain_fk, rigid_product
from retarget.input_guard import REASONS, check_sample
from retarget.one_euro import one_euro_update
from retarget.pinch import refine_pinch
from retarget.rotation_kernels import quat_to_matrix_into
from retarget.wrist_ik import arm_ik_step
from robots.errors import ConfigError

DISENGAGED = len(REASONS)  # arm code after the guard's codes: the clutch is released
N_DIAG = 9
# the packed configuration's arrays, in buffer order (the kernel unpacks them by these positions)
CONFIG_FLOAT = (
    "guard_p", "wf_p", "gf_p", "R_rig_tracking",
    "arm_placements", "arm_axes", "arm_T_jf", "T_base_armbase", "T_armbase_base", "arm_home", "arm_lo",
    "arm_hi", "arm_step_max", "ik_weights",
    "M", "base", "glove_open", "glove_span", "glove_lo",
    "tip_placements", "tip_axes", "tip_T", "pinch_p", "pose_matrix", "pose_mask",
    "lower", "upper", "max_step",
)  # fmt: skip
CONFIG_INT = ("arm_qidx", "tip_qidx", "tip_n", "pinch_cols", "pinch_ncols", "calibrated")
_MAX_NDIM = 5


def pack_config(
    arrays: dict[str, np.ndarray], names: tuple[str, ...], dtype
) -> tuple[np.ndarray, np.ndarray]:
    """``arrays[name]`` for ``names``, in order, as one flat ``dtype`` buffer, and the (len(names), 6)
    int64 layout the kernel reads them back with: offset, then the shape padded with ones."""
    missing = [n for n in names if n not in arrays]
    if missing:
        raise ConfigError(f"configuration arrays missing: {missing}")
    layout = np.ones((len(names), 1 + _MAX_NDIM), dtype=np.int64)
    parts, offset = [], 0
    for k, name in enumerate(names):
        given, want = np.asarray(arrays[name]), np.dtype(dtype)
        if given.dtype.kind != want.kind:
            raise ConfigError(f"configuration array {name!r} is {given.dtype}; its buffer holds {want}")
        a = np.ascontiguousarray(given, dtype=want)
        if a.ndim > _MAX_NDIM:
            raise ConfigError(f"configuration array {name!r} has {a.ndim} dimensions, at most {_MAX_NDIM}")
        layout[k, 0] = offset
        layout[k, 1 : 1 + a.ndim] = a.shape
        parts.append(a.ravel())
        offset += a.size
    return np.concatenate(parts) if parts else np.zeros(0, dtype), layout


@numba.njit(cache=True, inline="always")
def _span(buf, layout, k, n):
    o = layout[k, 0]
    return buf[o : o + n]


@numba.njit(cache=True, inline="always")
def _view1(buf, layout, k):
    return _span(buf, layout, k, layout[k, 1])


@numba.njit(cache=True, inline="always")
def _view2(buf, layout, k):
    d = layout[k]
    return _span(buf, layout, k, d[1] * d[2]).reshape((d[1], d[2]))


@numba.njit(cache=True, inline="always")
def _view3(buf, layout, k):
    d = layout[k]
    return _span(buf, layout, k, d[1] * d[2] * d[3]).reshape((d[1], d[2], d[3]))


@numba.njit(cache=True, inline="always")
def _view4(buf, layout, k):
    d = layout[k]
    return _span(buf, layout, k, d[1] * d[2] * d[3] * d[4]).reshape((d[1], d[2], d[3], d[4]))


@numba.njit(cache=True, inline="always")
def _view5(buf, layout, k):
    d = layout[k]
    return _span(buf, layout, k, d[1] * d[2] * d[3] * d[4] * d[5]).reshape((d[1], d[2], d[3], d[4], d[5]))


@numba.njit(cache=True)
def retarget_frame(  # noqa: C901, PLR0915  (the whole frame in one compiled call: the live path)
    x_in, i_in, t_s, rate_scale,
    # state, updated in place
    command, wg_last, wg_t, gg_last, gg_t, wf_x, wf_dx, wf_meta, gf_x, gf_dx, gf_meta, anchors, anchored,
    pinch_state,
    # configuration: packed arrays (pack_config), then scalars
    cfg_f, cfg_f_layout, cfg_i, cfg_i_layout, motion_scale, ik_iterations,
    # outputs
    out, diag, meta_out, wrist_targets,
) -> None:  # fmt: skip
    """One operator frame -> ``out`` (56,), the command within limits and the per-step change limit.

    ``rate_scale`` in (0, 1] scales the per-step change limits (arm IK and the final clamp): the time
    since the last command over the nominal period, when frames come faster than the nominal rate.
    """
    F, FL, I, IL = cfg_f, cfg_f_layout, cfg_i, cfg_i_layout  # noqa: E741  (views by CONFIG_* position)
    guard_p, wf_p, gf_p, R_rig_tracking = (
        _view1(F, FL, 0),
        _view1(F, FL, 1),
        _view1(F, FL, 2),
        _view2(F, FL, 3),
    )
    arm_placements, arm_axes, arm_T_jf = _view4(F, FL, 4), _view3(F, FL, 5), _view3(F, FL, 6)
    T_base_armbase, T_armbase_base = _view3(F, FL, 7), _view3(F, FL, 8)
    arm_home, arm_lo, arm_hi, arm_step_max = (
        _view2(F, FL, 9),
        _view2(F, FL, 10),
        _view2(F, FL, 11),
        _view2(F, FL, 12),
    )
    ik_weights = _view1(F, FL, 13)
    M, base = _view2(F, FL, 14), _view1(F, FL, 15)
    glove_open, glove_span, glove_lo = _view1(F, FL, 16), _view1(F, FL, 17), _view1(F, FL, 18)
    tip_placements, tip_axes, tip_T = _view5(F, FL, 19), _view4(F, FL, 20), _view4(F, FL, 21)
    pinch_p, pose_matrix, pose_mask = _view1(F, FL, 22), _view3(F, FL, 23), _view3(F, FL, 24)
    lower, upper, max_step = _view1(F, FL, 25), _view1(F, FL, 26), _view1(F, FL, 27)
    arm_qidx, tip_qidx, tip_n = _view2(I, IL, 0), _view3(I, IL, 1), _view2(I, IL, 2)
    pinch_cols, pinch_ncols, calibrated = _view2(I, IL, 3), _view1(I, IL, 4), _view1(I, IL, 5)
    now_ns, engaged = i_in[13], i_in[12] != 0
    target = command.copy()
    diag[:] = 0.0
    for i in range(2):
        diag[i, 7], diag[i, 8] = np.nan, np.nan
    # --- wrists: guard each side, filter both at once, then clutch mapping and IK per side ---
    wrist_in = np.full(14, np.nan)
    accepted = np.zeros(2, dtype=np.bool_)
    for i in range(2):
        pose = x_in[7 * i : 7 * i + 7].copy()
        code = check_sample(
            pose, i_in[4 + i] != 0, i_in[6 + i] != 0, i_in[i], now_ns, wg_last[i], wg_t[i], guard_p, True
        )
        if code == 0 and not engaged:
            code = DISENGAGED
        if code:
            diag[i, 0] = code
            anchored[i] = 0  # re-anchor on the next good, engaged sample
            continue
        if wf_meta[0] != 0.0 and wf_x[7 * i + 3] == wf_x[7 * i + 3]:  # keep the quaternion sign continuous
            dot = 0.0
            for k in range(3, 7):
                dot += wf_x[7 * i + k] * pose[k]
            if dot < 0.0:
                for k in range(3, 7):
                    pose[k] = -pose[k]
        wrist_in[7 * i : 7 * i + 7] = pose
        accepted[i] = True
    lag = 0.0
    if accepted[0] or accepted[1]:
        wrist = np.empty(14)
        one_euro_update(wrist_in, t_s, wf_x, wf_dx, wf_meta, wf_p, wrist)
        lag = wf_meta[2]
        T_rig_op, R_tr, T_target, T_arm_target = (
            np.empty((4, 4)),
            np.empty((3, 3)),
            np.empty((4, 4)),
            np.empty((4, 4)),
        )
        q6, err = np.empty(6), np.empty(2)
        for i in range(2):
            if not accepted[i]:
                continue
            quat_to_matrix_into(wrist[7 * i + 3 : 7 * i + 7], R_tr)
            for r in range(3):  # the operator's wrist in the rig frame
                for c in range(3):
                    T_rig_op[r, c] = (
                        R_rig_tracking[r, 0] * R_tr[0, c]
                        + R_rig_tracking[r, 1] * R_tr[1, c]
                        + R_rig_tracking[r, 2] * R_tr[2, c]
                    )
                T_rig_op[r, 3] = (
                    R_rig_tracking[r, 0] * wrist[7 * i]
                    + R_rig_tracking[r, 1] * wrist[7 * i + 1]
                    + R_rig_tracking[r, 2] * wrist[7 * i + 2]
                )
            T_rig_op[3, 0], T_rig_op[3, 1], T_rig_op[3, 2], T_rig_op[3, 3] = 0.0, 0.0, 0.0, 1.0
            arm = command[6 * i : 6 * i + 6]
            if not anchored[i]:  # engagement: remember where the operator and the robot's wrist are
                anchors[i, 0] = T_rig_op
                chain_fk(arm_placements[i], arm_axes[i], arm_qidx[i], arm_T_jf[i], arm, T_target)
                rigid_product(T_base_armbase[i], T_target, anchors[i, 1])
                anchored[i] = 1
            T_op0, T_w0 = anchors[i, 0], anchors[i, 1]
            for r in range(3):
                T_target[r, 3] = T_w0[r, 3] + motion_scale * (T_rig_op[r, 3] - T_op0[r, 3])
                for c in range(3):  # R_op @ R_op0^T @ R_wrist0
                    s = 0.0
                    for a in range(3):
                        s += T_rig_op[r, a] * (
                            T_op0[0, a] * T_w0[0, c] + T_op0[1, a] * T_w0[1, c] + T_op0[2, a] * T_w0[2, c]
                        )
                    T_target[r, c] = s
            T_target[3, 0], T_target[3, 1], T_target[3, 2], T_target[3, 3] = 0.0, 0.0, 0.0, 1.0
            wrist_targets[i] = T_target
            rigid_product(T_armbase_base[i], T_target, T_arm_target)
            arm_ik_step(
                arm_placements[i],
                arm_axes[i],
                arm_qidx[i],
                arm_T_jf[i],
                T_arm_target,
                arm,
                arm_home[i],
                arm_lo[i],
                arm_hi[i],
                arm_step_max[i] * rate_scale,
                ik_weights,
                ik_iterations,
                q6,
                err,
            )
            target[6 * i : 6 * i + 6] = q6
            diag[i, 2], diag[i, 3] = err[0], err[1]
    else:
        wf_meta[0] = 0.0
    # --- hands: guard each side, filter and map both at once, then pinch refinement per side ---
    glove_in = np.full(40, np.nan)
    have = np.zeros(2, dtype=np.bool_)
    for i in range(2):
        g = x_in[14 + 20 * i : 34 + 20 * i].copy()
        code = check_sample(
            g, i_in[8 + i] != 0, i_in[10 + i] != 0, i_in[2 + i], now_ns, gg_last[i], gg_t[i], guard_p, False
        )
        if code:
            diag[i, 1] = code
        else:
            glove_in[20 * i : 20 * i + 20] = g
            have[i] = True
    if have[0] or have[1]:
        angles = np.empty(40)
        one_euro_update(glove_in, t_s, gf_x, gf_dx, gf_meta, gf_p, angles)
        lag = max(lag, gf_meta[2])
        normalized = np.empty(40)
        for j in range(40):
            v = (angles[j] - glove_open[j]) / glove_span[j]
            normalized[j] = min(max(v, glove_lo[j]), 1.0)  # NaN (a held side) stays NaN
        q_hands = np.empty(44)
        for r in range(44):  # base + M @ normalized; a held side's NaNs map to nothing
            s = base[r]
            for j in range(40):
                if M[r, j] != 0.0 and normalized[j] == normalized[j]:
                    s += M[r, j] * normalized[j]
            q_hands[r] = min(max(s, lower[12 + r]), upper[12 + r])
        q22, pinch_diag = np.empty(22), np.empty(4)
        for i in range(2):
            if not have[i]:
                continue
            h = 12 + 22 * i
            refine_pinch(
                tip_placements[i],
                tip_axes[i],
                tip_qidx[i],
                tip_n[i],
                tip_T[i],
                pinch_cols,
                pinch_ncols,
                lower[h : h + 22],
                upper[h : h + 22],
                pinch_p,
                pose_matrix[i],
                pose_mask[i],
                calibrated[i] != 0,
                q_hands[22 * i : 22 * i + 22],
                normalized[20 * i : 20 * i + 20],
                pinch_state[i],
                q22,
                pinch_diag,
            )
            diag[i, 6], diag[i, 7], diag[i, 8] = pinch_diag[0], pinch_diag[2], pinch_diag[3]
            target[h : h + 22] = q22
    else:
        gf_meta[0] = 0.0
    meta_out[0] = lag
    # --- limits and per-step change limit on everything ---
    for j in range(56):
        side = (j // 6) if j < 12 else (j - 12) // 22
        clipped = min(max(target[j], lower[j]), upper[j])
        lim = max_step[j] * rate_scale
        step = min(max(clipped - command[j], -lim), lim)
        o = command[j] + step
        if clipped != target[j]:
            diag[side, 4] += 1.0
        if o != clipped:
            diag[side, 5] += 1.0
        out[j] = o
        command[j] = o
