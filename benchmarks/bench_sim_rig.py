"""SimRig performance on one core: physics real-time factor, render time per camera, and the full rig
(physics + three cameras) at 30 fps — side by side with MuJoCo's stock ``mujoco.Renderer`` as the peer,
at its default 4x multisampling, on the same scene without and with shadows. Then the full rig on
both cores, cameras rendered in the caller against in two worker processes.

    .venv/bin/python -m benchmarks.bench_sim_rig [--out benchmarks/results/sim_rig.md] [--cpu 0]

Pins the process (and Mesa llvmpipe's rasterizer threads) to one core before any GL context exists, and
unpins it for the two-core part.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path


def _pin(cpu: int) -> None:
    os.sched_setaffinity(0, {cpu})
    os.environ["LP_NUM_THREADS"] = "0"  # llvmpipe: rasterize on the calling thread only
    os.environ.setdefault("MUJOCO_GL", "egl")


def _time(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/sim_rig.md"))
    ap.add_argument("--cpu", type=int, default=0, help="core to pin to")
    ap.add_argument("--steps", type=int, default=300, help="control steps per measurement (30 fps)")
    ap.add_argument("--frames", type=int, default=40, help="frame sets per render measurement")
    args = ap.parse_args()
    _pin(args.cpu)

    from robots.sim_rig import SimRig, SimRigConfig
    from workflows.machine import describe

    results: dict = {"machine": describe(), "pinned_cpu": args.cpu}
    rig = SimRig(SimRigConfig(render=False))
    try:
        results["physics"] = _physics(rig, args.steps)
        results["render"] = _render(rig, args.frames)
        results["full_rig_224_3cams_30fps"] = _full_rig(args.steps)
    finally:
        rig.close()
    os.sched_setaffinity(0, range(os.cpu_count() or 1))  # the render workers need the second core
    results["two_cores_224_3cams"] = _two_cores(args.steps)
    _write(args.out, results)


def _scripted_steps(rig, steps: int, observe: bool) -> tuple[int, float]:
    """(control steps, wall s) of the scripted Stack Cup grasp (contacts included), observing each step
    (images included) when ``observe``."""
    from robots.tasks.stack_cup_script import StackCupScript

    rig.reset(1)
    traj = StackCupScript(rig).grasp_phase()
    n = min(steps, round(traj.duration * rig.fps))
    if observe:
        rig.observe()
    t0 = time.perf_counter()
    for k in range(n):
        rig.command(traj.at((k + 1) / rig.fps))
        rig.step()
        if observe:
            rig.observe()
    return n, time.perf_counter() - t0


def _physics(rig, steps: int) -> dict:
    """1. Physics alone, during a scripted Stack Cup episode (contacts, grasp)."""
    n, wall = _scripted_steps(rig, steps, observe=False)
    return {
        "control_steps": n,
        "substeps_per_control_step": rig.n_substeps,
        "physics_dt_s": rig.physics_dt,
        "ms_per_control_step": 1000 * wall / n,
        "real_time_factor": (n / rig.fps) / wall,
    }


def _render(rig, frames: int) -> dict:
    """2. Render time per camera: ours against the stock renderer, same model and state."""
    import mujoco

    from robots.offscreen import CameraRenderer
    from robots.sim_rig import SimRig, SimRigConfig

    cams = rig.camera_names
    shadow_rig = SimRig(SimRigConfig(render=False, shadows=True))
    shadow_rig.reset(1)
    shadow_rig.data.qpos[:] = rig.data.qpos  # same state, cups included
    mujoco.mj_forward(shadow_rig.model, shadow_rig.data)
    render = {}
    for h, w in ((128, 128), (224, 224), (480, 640)):
        ours = CameraRenderer(rig.model, h, w)
        for c in cams:
            ours.render(rig.data, c)
        t_ours = _time(lambda r=ours: [r.render(rig.data, c) for c in cams], frames)
        ours.close()
        per_cam = {"ours": statistics.median(t_ours) / len(cams)}
        for label, r_ in (("stock", rig), ("stock_shadows", shadow_rig)):
            r_.model.vis.quality.offsamples = 4  # MuJoCo's default
            stock = mujoco.Renderer(r_.model, h, w)

            def stock_set(r=stock, d=r_.data):
                for c in cams:
                    r.update_scene(d, camera=c)
                    r.render()

            stock_set()
            per_cam[label] = statistics.median(_time(stock_set, frames)) / len(cams)
            stock.close()
        render[f"{h}x{w}"] = {
            "ours_ms_per_camera": 1000 * per_cam["ours"],
            "stock_ms_per_camera": 1000 * per_cam["stock"],
            "stock_shadows_ms_per_camera": 1000 * per_cam["stock_shadows"],
            "speedup_vs_stock": per_cam["stock"] / per_cam["ours"],
            "speedup_vs_stock_shadows": per_cam["stock_shadows"] / per_cam["ours"],
        }
    shadow_rig.close()
    return render


def _full_rig(steps: int) -> dict:
    """3. The full rig: physics + three 224x224 cameras every control step at 30 fps."""
    from robots.sim_rig import SimRig, SimRigConfig

    full = SimRig(SimRigConfig(image_size=(224, 224)))
    try:
        n, wall = _scripted_steps(full, steps, observe=True)
    finally:
        full.close()
    return {
        "control_steps": n,
        "ms_per_control_step": 1000 * wall / n,
        "budget_ms": 1000 / full.fps,
        "real_time_factor": (n / full.fps) / wall,
    }


def _two_cores(steps: int, rounds: int = 3) -> dict:
    """4. The full rig on every core: rendering in the caller against ``render_workers = 2``, for a
    caller that reads each frame's images at once (a policy) and one that hands them on, reading frame
    k's after frame k + 1 is observed (the recorder's encoder threads). Median of ``rounds``
    interleaved runs (this machine's speed drifts); a hash of every image checks the modes agree."""
    runs: dict[str, list[dict]] = {}
    for _ in range(rounds):
        for workers in (0, 2):
            for reader in ("at_once", "handed_on"):
                run = _two_core_run(steps, workers, reader)
                runs.setdefault(f"workers{workers}_{reader}", []).append(run)
    out: dict = {}
    for key, rs in runs.items():
        best = sorted(rs, key=lambda r: r["ms_per_control_step"])[len(rs) // 2]
        out[key] = best | {"rounds_ms": [r["ms_per_control_step"] for r in rs]}
    out["images_identical"] = len({r["images_sha256"] for rs in runs.values() for r in rs}) == 1
    return out


def _two_core_run(steps: int, workers: int, reader: str) -> dict:
    import hashlib

    from robots.sim_rig import SimRig, SimRigConfig
    from robots.tasks.stack_cup_script import StackCupScript

    rig = SimRig(SimRigConfig(image_size=(224, 224), render_workers=workers))
    try:
        rig.reset(1)
        traj = StackCupScript(rig).grasp_phase()
        n = min(steps, round(traj.duration * rig.fps))
        digest = hashlib.sha256()

        def take(images, d=digest, cams=rig.camera_names):
            for c in cams:
                d.update(images[c].tobytes())

        lag = 0 if reader == "at_once" else 1  # handed on: frame k is read once frame k + 1 is observed
        held = [rig.observe().images]
        t0 = time.perf_counter()
        for k in range(n):
            rig.command(traj.at((k + 1) / rig.fps))
            rig.step()
            held.append(rig.observe().images)
            while len(held) > lag:
                take(held.pop(0))
        while held:
            take(held.pop(0))
        wall = time.perf_counter() - t0
    finally:
        rig.close()
    return {
        "control_steps": n,
        "ms_per_control_step": 1000 * wall / n,
        "real_time_factor": (n / rig.fps) / wall,
        "images_sha256": digest.hexdigest(),
    }


def _write(path: Path, r: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.with_suffix(".json").write_text(json.dumps(r, indent=2) + "\n")
    m, ph = r["machine"], r["physics"]
    lines = [
        "# SimRig performance (one core)",
        "",
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, pinned to CPU {r['pinned_cpu']}; "
        f"Python {m['python']}, MuJoCo {m.get('mujoco')}, {m['platform']}. Rendering: EGL on Mesa llvmpipe, "
        "one rasterizer thread.",
        "",
        "Command: `.venv/bin/python -m benchmarks.bench_sim_rig`",
        "",
        "## Physics (scripted Stack Cup grasp, contacts included)",
        "",
        f"- {ph['substeps_per_control_step']} steps of {ph['physics_dt_s'] * 1000:.2f} ms per "
        f"30 fps control step: {ph['ms_per_control_step']:.2f} ms per control step, "
        f"real-time factor **{ph['real_time_factor']:.1f}x**",
        "",
        "## Render time per camera (median of frame sets of 3 cameras)",
        "",
        "Ours: `robots.offscreen.CameraRenderer` (no multisampling, no shadows). Peer: `mujoco.Renderer`",
        "at MuJoCo's default 4x multisampling, on the same scene without and with shadows.",
        "",
        "| H x W | ours, ms | stock, ms | stock + shadows, ms | stock / ours | stock + shadows / ours |",
        "|---|---|---|---|---|---|",
    ]
    for res, v in r["render"].items():
        lines.append(
            f"| {res} | {v['ours_ms_per_camera']:.2f} | {v['stock_ms_per_camera']:.2f} | "
            f"{v['stock_shadows_ms_per_camera']:.2f} | {v['speedup_vs_stock']:.2f}x | "
            f"{v['speedup_vs_stock_shadows']:.2f}x |"
        )
    f = r["full_rig_224_3cams_30fps"]
    lines += [
        "",
        "## Full rig: physics + three 224x224 cameras every control step",
        "",
        f"- {f['ms_per_control_step']:.1f} ms per control step against a {f['budget_ms']:.1f} ms budget "
        f"at 30 fps: real-time factor **{f['real_time_factor']:.2f}x** (target: > 1)",
        "",
    ]
    t = r["two_cores_224_3cams"]
    lines += [
        "## Full rig on both cores: the cameras rendered in worker processes (`render_workers = 2`)",
        "",
        "Physics + three 224x224 cameras every control step, unpinned. `robots/render_pool.py` renders",
        "in two processes (MuJoCo's bindings hold the GIL while rendering, so threads cannot overlap);",
        "a caller that reads the images at once gets its cameras side by side, one that hands them on",
        "(the recorder's encoder threads: frame k read after frame k + 1 is observed) also overlaps",
        "them with the physics and with the next frame. Median of 3 interleaved runs per row.",
        "",
        "| images | rendered in the caller, ms (RTF) | `render_workers = 2`, ms (RTF) | speed-up |",
        "|---|---|---|---|",
    ]
    for reader, label in (("at_once", "read at once (a policy)"), ("handed_on", "handed on (recording)")):
        a, b = t[f"workers0_{reader}"], t[f"workers2_{reader}"]
        lines.append(
            f"| {label} | {a['ms_per_control_step']:.1f} ({a['real_time_factor']:.2f}x) | "
            f"{b['ms_per_control_step']:.1f} (**{b['real_time_factor']:.2f}x**) | "
            f"{a['ms_per_control_step'] / b['ms_per_control_step']:.2f}x |"
        )
    same = "identical, byte for byte" if t["images_identical"] else "DIFFERENT"
    lines += [
        "",
        f"Every image of the four runs hashed: {same}"
        " (`tests/test_render_pool.py` checks it frame by frame).",
        "",
    ]
    path.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
