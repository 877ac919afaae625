"""Retargeting cost and quality on one core, side by side with peers on the same input stream.

    .venv/bin/pip install -e '.[bench]' && .venv/bin/python -m benchmarks.bench_retarget

- ours: the full 56-DoF ``Retargeter`` per frame (guards, One-Euro filters, clutch mapping, two arm
  IK steps, two glove maps, pinch refinement; one compiled call), median and p99;
- hands, peer: dex-retargeting 0.5.0's vector optimizer on the vendor's SharpaWave URDF, fed the
  wrist-to-fingertip vectors of the same frames (its native input, as a hand tracker would give);
- arms: ours (compiled box-constrained DLS) against PlaCo's QP (the reference solver, same tasks and
  limits) and, as the peer, one Pinocchio damped-least-squares iteration per frame, same targets;
- pinch refinement on vs off: robot thumb-to-fingertip gap on the frames where the operator pinches;
- the One-Euro wrist filter: measured lag and jitter reduction against the raw stream;
- in-process latency of the live path: newest sample in -> command out, with a real-time loop.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def _stats(xs_s: list[float]) -> dict[str, float]:
    a = np.array(xs_s) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)), "n": int(a.size)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/retarget.md"))
    ap.add_argument("--cpu", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=30.0, help="length of the synthetic operator stream")
    ap.add_argument("--sharpa-dir", type=Path, default=Path("../shared/models/sharpa_wave"))
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.cpu})

    from retarget.retargeter import RetargetConfig, Retargeter
    from teleop.sources import frames_from_recording
    from teleop.synthetic_operator import write_calibration_session, write_session
    from workflows.machine import describe
    from workflows.retarget_cli import calibrator_from_recording

    tmp = Path(tempfile.mkdtemp(prefix="lima_bench_"))
    session = write_session(tmp / "session.jsonl", seconds=args.seconds)
    profile = calibrator_from_recording(write_calibration_session(tmp / "cal.jsonl"), "synthetic").compute()
    frames = list(frames_from_recording(session, 30.0))
    results: dict = {"machine": describe(), "pinned_cpu": args.cpu, "frames": len(frames)}
    rt = Retargeter(profile, RetargetConfig(fps=30))
    side = "right"
    targets, commands = _full_retarget(rt, frames, results)
    _arms(side, targets[side], results)
    _hands(rt, side, frames, commands, args.sharpa_dir, results)
    _pinch(rt, profile, side, frames, results)
    _wrist_filter(rt, results)
    _live_latency(profile, tmp, results)
    os.sched_setaffinity(0, range(os.cpu_count() or 1))  # the recording loop and its render workers
    results["in_recording_loop"] = {str(w): _in_recording_loop(w, tmp) for w in (0, 2)}
    _write(args.out, results)


def _full_retarget(rt, frames, results: dict) -> tuple[dict[str, list[np.ndarray]], list[np.ndarray]]:
    """Ours, the whole retarget: hot, paced as a 30 fps loop calls it, with and without pinch frames.
    Returns each side's wrist targets and the commands, which the arm and hand measurements replay."""
    from robots.rig_description import home_configuration

    targets: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    rt.reset(home_configuration())
    for f in frames[:60]:  # warm-up: compiled code loaded, caches hot
        rt.step(f, now_ns=f.t_ns)
    rt.reset(home_configuration())
    times, commands, pinching = [], [], []
    for f in frames:
        r = rt.step(f, now_ns=f.t_ns)
        times.append(r.compute_s)
        commands.append(r.command)
        pinching.append(any(d.pinch_finger for d in r.sides.values()))
        for s_, d_ in r.sides.items():
            if d_.T_base_target is not None:
                targets[s_].append(d_.T_base_target)
    results["ours_full_56dof"] = _stats(times)
    # the same frames, but one every 33 ms as a 30 fps loop runs them (the CPU idles in between)
    rt.reset(home_configuration())
    paced = []
    for f in frames[:150]:
        time.sleep(1 / 30)
        t0 = time.perf_counter()
        rt.step(f, now_ns=f.t_ns)
        paced.append(time.perf_counter() - t0)
    results["ours_full_56dof_paced_30hz"] = _stats(paced)
    results["ours_full_56dof_no_pinch_frames"] = _stats(
        [t for t, p in zip(times, pinching, strict=True) if not p]
    )
    results["ours_full_56dof_pinch_frames"] = _stats([t for t, p in zip(times, pinching, strict=True) if p])
    return targets, commands


def _in_recording_loop(render_workers: int, tmp: Path) -> dict:
    """The retarget as the 30 fps recording loop calls it, cold: once a tick, after the tick's
    observation, with the second core busy (JPEG encoding, writing and, with render workers, the
    cameras). Two Stack Cup episodes of the scripted expert, three 224x224 cameras, real time."""
    from retarget.profile import CalibrationProfile
    from robots.sim_rig import SimRig, SimRigConfig
    from teleop.experts import ExpertOperator, make_expert
    from teleop.recording import record_episodes

    profile = CalibrationProfile.default("scripted")
    times: list[float] = []
    out = tmp / f"loop_{render_workers}"
    with SimRig(SimRigConfig(image_size=(224, 224), render_workers=render_workers)) as rig:
        kept = record_episodes(
            rig, lambda i: ExpertOperator(make_expert("stack_cup", rig, profile=profile, seed=i)), out, 2, 60,
            profile=profile, realtime=True, on_tick=lambda t: times.append(t.result.compute_s),
            log=lambda _: None,
        )  # fmt: skip
    from recorder.episode_file import inspect_episode

    late = sum(int(inspect_episode(k.path).counts.get("late_ticks", 0)) for k in kept)
    return _stats(times[30:]) | {"ticks": sum(k.frames for k in kept), "late_ticks": late}


def _arms(side: str, targets: list[np.ndarray], results: dict) -> None:
    """Arms alone: ours (compiled DLS, called from Python) and PlaCo against one Pinocchio DLS
    iteration, on the same wrist targets."""
    import pinocchio as pin

    from retarget.wrist_ik import WristIK, WristIKConfig
    from robots.layout import ARM_SLICES
    from robots.rig_description import RigDescription, home_configuration
    from robots.urdf_io import urdf_string

    desc = RigDescription()
    arm: dict[str, tuple[list[float], list[float]]] = {}
    for solver in ("dls", "placo"):
        ik = WristIK(side, desc, WristIKConfig(dt=1 / 30, solver=solver))
        q = home_configuration()[ARM_SLICES[side]]
        ts_, es_ = [], []
        for T in targets:
            t0 = time.perf_counter()
            q, pe, _ = ik.solve(T, q)
            ts_.append(time.perf_counter() - t0)
            es_.append(pe)
        arm[solver] = (ts_, es_)
    model = pin.buildModelFromXML(urdf_string(desc.arm_wrist_tree(side)))
    data = model.createData()
    fid = model.getFrameId(f"{side}_hand_flange")
    T_arm_base = np.linalg.inv(desc.T_base_armbase(side))
    qd = home_configuration()[ARM_SLICES[side]].copy()
    t_dls, e_dls = [], []
    for T in targets:
        t0 = time.perf_counter()
        target = pin.SE3(T_arm_base @ T)
        pin.framesForwardKinematics(model, data, qd)
        err = pin.log6(data.oMf[fid].actInv(target)).vector
        J = pin.computeFrameJacobian(model, data, qd, fid, pin.LOCAL)
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), err)
        qd = np.clip(pin.integrate(model, qd, dq), model.lowerPositionLimit, model.upperPositionLimit)
        t_dls.append(time.perf_counter() - t0)
        pin.framesForwardKinematics(model, data, qd)
        e_dls.append(float(np.linalg.norm(data.oMf[fid].translation - target.translation)))
    for solver, (ts_, es_) in arm.items():
        results[f"arm_{solver}"] = {**_stats(ts_), "mean_residual_mm": 1e3 * float(np.mean(es_))}
    results["arm_pinocchio_dls_1iter"] = {**_stats(t_dls), "mean_residual_mm": 1e3 * float(np.mean(e_dls))}


def _hands(rt, side: str, frames, commands, sharpa_dir: Path, results: dict) -> None:
    """Hands alone: ours (glove map + pinch) against dex-retargeting's vector optimizer."""
    from robots.layout import HAND_SLICES

    hand, refiner = rt.hands[side], rt.pinch[side]
    t_ours_hand = []
    for f in frames:
        if f.glove[side] is None:
            continue
        t0 = time.perf_counter()
        n = hand.normalize(f.glove[side])
        refiner(hand.joints(n), n)
        t_ours_hand.append(time.perf_counter() - t0)
    results["hand_ours_map_plus_pinch"] = _stats(t_ours_hand)
    q22s = np.array([c[HAND_SLICES[side]] for c in commands])
    try:
        results["hand_dex_retargeting_vector"] = _dex_retargeting(side, q22s, sharpa_dir)
    except ImportError as exc:
        results["hand_dex_retargeting_vector"] = {"skipped": f"dex-retargeting not installed ({exc})"}


def _dex_retargeting(side: str, q22s: np.ndarray, sharpa_dir: Path) -> dict:
    """dex-retargeting's vector optimizer on the vendor's URDF, fed the palm-to-fingertip vectors of our
    retargeted hand frame by frame (its native input): time and fingertip error."""
    import pinocchio as pin
    from dex_retargeting.retargeting_config import RetargetingConfig

    from robots.sharpa_wave import HAND_JOINTS, fingertip_links

    urdf = sharpa_dir / f"{side}_sharpa_wave" / f"{side}_sharpa_wave.urdf"
    tips = fingertip_links(side)
    cfg = RetargetingConfig(
        type="vector",
        urdf_path=str(urdf),
        target_origin_link_names=[f"{side}_hand_C_MC"] * 5,
        target_task_link_names=tips,
        target_link_human_indices=np.array([[0] * 5, [1, 2, 3, 4, 5]]),
        low_pass_alpha=1.0,  # no smoothing: its default 0.1 lags badly
    )
    dex = cfg.build()
    hmodel = pin.buildModelFromUrdf(str(urdf))
    hdata = hmodel.createData()
    jn = [f"{side}_{n}" for n in HAND_JOINTS]
    qidx = [hmodel.idx_qs[hmodel.getJointId(n)] for n in jn]
    root, tip_ids = hmodel.getFrameId(f"{side}_hand_C_MC"), [hmodel.getFrameId(t) for t in tips]

    def tip_vectors(q22) -> np.ndarray:
        qq = pin.neutral(hmodel)
        qq[qidx] = q22
        pin.framesForwardKinematics(hmodel, hdata, qq)
        o = hdata.oMf[root]
        return np.stack([(o.inverse() * hdata.oMf[t]).translation for t in tip_ids])

    refs = [tip_vectors(q22) for q22 in q22s]
    t_dex, e_dex = [], []
    order = [dex.joint_names.index(n) for n in jn]
    for ref in refs:
        t0 = time.perf_counter()
        qdex = dex.retarget(ref)
        t_dex.append(time.perf_counter() - t0)
        got = tip_vectors(np.asarray(qdex)[order])
        e_dex.append(float(np.linalg.norm(got - ref, axis=1).mean()))
    return {**_stats(t_dex), "mean_fingertip_error_mm": 1e3 * float(np.mean(e_dex))}


def _pinch(rt, profile, side: str, frames, results: dict) -> None:
    """Does pinch refinement help? The robot's thumb-to-fingertip gap where the operator pinches."""
    from retarget.pinch import PinchConfig
    from retarget.retargeter import RetargetConfig, Retargeter
    from robots.layout import HAND_SLICES
    from robots.rig_description import home_configuration

    def pinch_gaps(enabled: bool) -> list[float]:
        r2 = Retargeter(profile, RetargetConfig(fps=30, pinch=PinchConfig(enabled=enabled)))
        r2.reset(home_configuration())
        gaps = []
        for f in frames:
            res = r2.step(f, now_ns=f.t_ns)
            if f.glove[side] is None:
                continue
            finger, w = rt.pinch[side].intent(rt.hands[side].normalize(f.glove[side]))
            if finger is not None and w >= 1.0:
                k = ("thumb", "index", "middle", "ring", "pinky").index(finger)
                tips_ = rt.pinch[side].fingertips(res.command[HAND_SLICES[side]])
                gaps.append(float(np.linalg.norm(tips_[k] - tips_[0])))
        return gaps

    on, off = pinch_gaps(True), pinch_gaps(False)
    results["pinch"] = {
        "frames_with_full_pinch_intent": len(on),
        "gap_mm_refined": 1e3 * float(np.mean(on)) if on else float("nan"),
        "gap_mm_unrefined": 1e3 * float(np.mean(off)) if off else float("nan"),
        "contact_distance_mm": 1e3 * rt.config.pinch.contact_distance,
    }


def _wrist_filter(rt, results: dict) -> None:
    """The One-Euro wrist filter: its real lag and jitter reduction on a noisy synthetic wrist path."""
    from retarget.one_euro import OneEuroFilter
    from teleop.synthetic_operator import operator_motion

    filt = OneEuroFilter(rt.config.wrist_filter)
    rng = np.random.default_rng(1)
    ts = np.arange(0, 20, 1 / 120)
    clean = np.array([operator_motion("right", t)[0][:3] for t in ts])
    noisy = clean + rng.normal(0, 0.0005, clean.shape)
    out = np.array([filt(np.r_[p, 1, 0, 0, 0], t)[:3] for p, t in zip(noisy, ts, strict=True)])
    shifts = np.arange(0, 40)
    errs = [np.abs(out[100 + s :] - clean[100 : len(clean) - s]).mean() for s in shifts]
    lag = shifts[int(np.argmin(errs))] / 120
    hp = lambda x: np.diff(x, n=2, axis=0)  # noqa: E731  (high-pass: second difference)
    results["wrist_filter"] = {
        "measured_lag_ms": 1e3 * lag,
        "reported_lag_ms_median": 1e3 * float(statistics.median(filt_lag(rt.config.wrist_filter, noisy, ts))),
        "jitter_reduction": float(hp(noisy - clean).std() / hp(out - clean).std()),
        "noise_std_mm": 0.5,
    }


def _live_latency(profile, tmp: Path, results: dict) -> None:
    """In-process latency of the live path: device threads that only hand samples over (as the Manus and
    tracker drivers do), a recorded stream played back in real time at 250 Hz trackers / 120 Hz
    gloves, per tick and per sample."""
    from retarget.retargeter import Retargeter
    from robots.sim_rig import SimRig
    from teleop.loop import TeleopLoop
    from teleop.sources import ReplayOperator
    from teleop.synthetic_operator import write_session

    live = write_session(tmp / "live.jsonl", seconds=8.0, tracker_hz=250, glove_hz=120)
    results["live_latency"] = {"tracker_hz": 250, "glove_hz": 120}
    for mode in ("tick", "sample"):
        with SimRig(render=False, task=None) as rig:
            op = ReplayOperator(live).start()
            rt_live = Retargeter(profile)
            proc: list[float] = []
            step = rt_live.step

            def timed_step(frame, now_ns=None, dt_s=None, _step=step, _proc=proc):
                res = _step(frame, now_ns=now_ns, dt_s=dt_s)
                _proc.append(res.compute_s)
                return res

            rt_live.step = timed_step  # type: ignore[method-assign]
            try:
                loop = TeleopLoop(rig, op, rt_live, realtime=True, retarget_on=mode)
                loop.run(150)
            finally:
                op.stop()
            results["live_latency"][mode] = {
                "sample_in_to_command_out": loop.latency_summary(),
                "processing_ms": _stats(proc),
                "achieved_fps": loop.stats.achieved_fps,
                "retargeted_frames": loop.stats.retargeted_frames,
                "ticks": loop.stats.ticks,
            }


def filt_lag(cfg, noisy, ts):
    from retarget.one_euro import OneEuroFilter

    f = OneEuroFilter(cfg)
    lags = []
    for p, t in zip(noisy, ts, strict=True):
        f(np.r_[p, 1, 0, 0, 0], t)
        lags.append(f.lag_s)
    return lags[100:]


def _row(label: str, st: dict) -> str:
    return f"| {label} | {st['median_ms']:.3f} | {st['p99_ms']:.3f} |"


def _write(path: Path, r: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.with_suffix(".json").write_text(json.dumps(r, indent=2) + "\n")
    m, dex, a, pl, d = (
        r["machine"],
        r["hand_dex_retargeting_vector"],
        r["arm_dls"],
        r["arm_placo"],
        r["arm_pinocchio_dls_1iter"],
    )
    hand, pinch, wf, live = r["hand_ours_map_plus_pinch"], r["pinch"], r["wrist_filter"], r["live_latency"]
    lines = [
        "# Retargeting (one core)",
        "",
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, pinned to CPU {r['pinned_cpu']}; "
        f"Python {m['python']}. Input: a synthetic operator stream (`teleop.synthetic_operator`), "
        f"{r['frames']} frames at 30 fps, trackers 120 Hz, gloves 90 Hz, synthetic calibration.",
        "",
        "Command: `.venv/bin/pip install -e '.[bench]' && .venv/bin/python -m benchmarks.bench_retarget`",
        "",
        "| what | median, ms | p99, ms |",
        "|---|---|---|",
        _row("ours, full 56-DoF retarget per frame", r["ours_full_56dof"]),
        _row("ours, frames without a pinch", r["ours_full_56dof_no_pinch_frames"]),
        _row("ours, frames with pinch refinement", r["ours_full_56dof_pinch_frames"]),
        _row(
            "ours, one frame every 33 ms (idle CPU between frames, as in a 30 fps loop)",
            r["ours_full_56dof_paced_30hz"],
        ),
        _row("one arm, ours (compiled DLS, box limits, 2 iterations; called from Python)", a),
        _row("one arm, PlaCo QP (reference solver, same tasks and limits)", pl),
        _row("one arm, peer: Pinocchio DLS, 1 iteration, clipped", d),
        _row("one hand, ours (glove map + pinch refinement)", hand),
    ]
    if "median_ms" in dex:
        lines.append(_row("one hand, peer: dex-retargeting vector optimizer", dex))
    ratio = f"Ratios: arm, Pinocchio DLS / ours time {d['median_ms'] / a['median_ms']:.2f}x, PlaCo / ours "
    ratio += (
        f"{pl['median_ms'] / a['median_ms']:.2f}x (mean wrist residual: ours {a['mean_residual_mm']:.3f} mm, "
    )
    ratio += f"PlaCo {pl['mean_residual_mm']:.3f} mm, Pinocchio DLS {d['mean_residual_mm']:.3f} mm)."
    if "median_ms" in dex:
        ratio += f" Hand, dex-retargeting / ours time {dex['median_ms'] / hand['median_ms']:.1f}x "
        ratio += f"(its mean fingertip error against its reference: {dex['mean_fingertip_error_mm']:.2f} mm)."
    else:
        ratio += f" Hand peer: {dex.get('skipped')}"
    lines += [
        "",
        ratio,
        "",
        "## Pinch refinement",
        "",
        f"On {pinch['frames_with_full_pinch_intent']} frames where the operator pinches, the robot "
        f"thumb-to-fingertip gap is {pinch['gap_mm_refined']:.1f} mm with refinement and "
        f"{pinch['gap_mm_unrefined']:.1f} mm without (pads touch at {pinch['contact_distance_mm']:.0f} mm).",
        "",
        "## Wrist filter (One-Euro)",
        "",
        f"Measured lag {wf['measured_lag_ms']:.1f} ms (reported by the filter: median "
        f"{wf['reported_lag_ms_median']:.1f} ms); jitter (second difference) reduced "
        f"{wf['jitter_reduction']:.1f}x for {wf['noise_std_mm']} mm tracker noise.",
        "",
        "## Live path latency (real-time loop at 30 fps; samples replayed by threads at 250 / 120 Hz)",
        "",
        "Sample in (the moment a device thread hands it to the process's operator state) -> command",
        "handed to the rig, for the newest sample of each command. Tick-driven: the sample waits for the",
        "next 30 fps tick.",
        "Sample-driven (`TeleopLoop(retarget_on='sample')`): each sample wakes the retargeting thread.",
        "",
        "| mode | latency median, ms | latency p99, ms | retarget median, ms | retarget p99, ms "
        "| commands / ticks | fps |",
        "|---|---|---|---|---|---|---|",
    ]
    loop = r["in_recording_loop"]
    lines_loop = [
        "",
        "## In the recording loop (cold, the second core busy)",
        "",
        "`lima-teleop record`'s loop on the simulated rig (three 224x224 cameras, the Stack Cup expert, real",
        "time, 2 episodes, unpinned): the retarget's own time, once a tick right after the tick's",
        "observation, while JPEG encoding, the writer and (with render workers) the cameras keep the other",
        "core busy. The hot figure above is the same retarget called back to back.",
        "",
        "| cameras rendered | retarget median, ms | p99, ms | late ticks / ticks |",
        "|---|---|---|---|",
        *[
            f"| {'in the loop' if w == '0' else f'in {w} worker processes'} | {v['median_ms']:.3f} | "
            f"{v['p99_ms']:.3f} | {v['late_ticks']} / {v['ticks']} |"
            for w, v in loop.items()
        ],
    ]
    for mode in ("tick", "sample"):
        lv = live[mode]
        lat, pr = lv["sample_in_to_command_out"], lv["processing_ms"]
        lines.append(
            f"| {mode}-driven | {lat['median_ms']:.3f} | {lat['p99_ms']:.3f} | {pr['median_ms']:.3f} "
            f"| {pr['p99_ms']:.3f} | {lv['retargeted_frames']} / {lv['ticks']} | {lv['achieved_fps']:.1f} |"
        )
    lines += lines_loop
    lines.append("")
    path.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
