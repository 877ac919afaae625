"""LiMA tiny on this CPU: training throughput, and inference latency per chunk, synchronous (Dreamer
every step) against asynchronous (Dreamer every delta_t steps), in one run.

    .venv/bin/python -m benchmarks.bench_lima [--out benchmarks/results/lima_tiny.md]

Amortized asynchronous latency is the paper's (T_D + delta_t * T_R) / delta_t, with T_D and T_R the
measured Dreamer and Refiner times; it is also measured directly as wall time per runtime step. The
paper reports 0.325 s against 0.45 s (ratio 0.72) on its GPU setup; the goal here is at most 0.6.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/lima_tiny.md"))
    ap.add_argument("--train-steps", type=int, default=30)
    ap.add_argument("--act-steps", type=int, default=48)
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of every thread placement")
    args = ap.parse_args()
    torch.set_num_threads(2)
    from lima.configuration_lima import preset
    from lima.trainer import TrainConfig, train
    from workflows.machine import describe

    tmp = Path(tempfile.mkdtemp(prefix="lima_bench_"))
    subprocess.run(
        [str(Path(sys.executable).parent / "lima-teleop"), "record", "--episodes", "2", "--seconds", "3",
         "--out", str(tmp / "eps"), "--image-size", "128"],
        check=True, capture_output=True,
    )  # fmt: skip
    tc = TrainConfig(steps=args.train_steps, batch_size=8, warmup_steps=5, decay_steps=args.train_steps,
                     num_workers=2, log_every=5, checkpoint_every=10_000)  # fmt: skip
    t0 = time.perf_counter()
    run = train(tmp / "eps", tmp / "run", "tiny", tc, progress=False)
    wall = time.perf_counter() - t0
    hist = json.loads((run / "history.json").read_text())
    rates = [h["samples_per_s"] for h in hist[1:]] or [h["samples_per_s"] for h in hist]
    results = {
        "machine": describe(),
        "train": {"steps": args.train_steps, "batch_size": 8, "samples_per_s": statistics.median(rates),
                  "wall_s_including_setup": wall},
    }  # fmt: skip
    cfg = preset("tiny")
    # the same runtime over a Dreamer as costly as the Refiner (the tiny recipe before issue 22: wider,
    # deeper, four denoising steps), where overlapping the two systems can save the most
    heavy_cfg = preset("tiny", dreamer_width=192, dreamer_depth=4, dreamer_steps=4)
    heavy_tc = dataclasses.replace(tc, steps=5, warmup_steps=1, decay_steps=5)
    heavy = train(tmp / "eps", tmp / "heavy", heavy_cfg, heavy_tc, progress=False)
    results["chunk_smoothing"] = _smoothing_options(tmp / "eps")
    results["inference"] = _summarize(_inference(run, args.act_steps, args.rounds), cfg.delta_t)
    results["inference_heavy_dreamer"] = _summarize(_inference(heavy, args.act_steps, args.rounds),
                                                    heavy_cfg.delta_t)  # fmt: skip
    sync, inf = results["inference"]["sync"], results["inference"]
    asy, best = inf[inf["fastest_async"]], inf["fastest_async"]
    sync_latency = inf["sync_latency_s"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(results, indent=2) + "\n")
    m, inf = results["machine"], results["inference"]
    lines = [
        "# LiMA tiny on CPU",
        "",
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, torch {m.get('torch')}, 2 threads.",
        "",
        "Command: `.venv/bin/python -m benchmarks.bench_lima`",
        "",
        f"- Training throughput (tiny, batch 8, 3 cameras at 128 px, 2 loader workers): "
        f"**{results['train']['samples_per_s']:.1f} samples/s**.",
        f"- Inference per chunk (K = {cfg.chunk}, bridge steps {cfg.bridge.sampling_steps}, Dreamer steps "
        f"{cfg.dreamer_steps}): Dreamer T_D = {sync['dreamer_s'] * 1e3:.1f} ms, Refiner T_R = "
        f"{sync['refiner_s'] * 1e3:.1f} ms (medians, synchronous run, 2 threads).",
        f"- Synchronous (Dreamer every step): {sync_latency * 1e3:.1f} ms per chunk; asynchronous amortized "
        f"(T_D + {cfg.delta_t} T_R) / {cfg.delta_t} = {inf['amortized_s'] * 1e3:.1f} ms: ratio "
        f"**{inf['ratio_amortized_over_sync']:.2f}** (paper 0.72, goal <= 0.6).",
        f"- Measured wall time per runtime step, fastest placement ({best}): asynchronous "
        f"{asy['wall_per_step_s'] * 1e3:.1f} ms against synchronous {sync['wall_per_step_s'] * 1e3:.1f} ms: "
        f"ratio **{inf['ratio_wall_async_over_sync']:.2f}** (goal <= 0.6).",
        "",
        "## Thread placement of the asynchronous runtime (2 cores)",
        "",
        f"Wall time per runtime step over {args.act_steps} steps, median of {args.rounds} interleaved "
        "rounds; threads = intra-op threads (`lima.runtime.RuntimeThreads`): the Refiner's run on the "
        "calling thread, the Dreamer's on its worker. The synchronous run uses 2 threads for both.",
        "",
        "The tiny preset (its Dreamer is a small part of a step, so overlapping it saves little):",
        "",
        *_placement_table(inf),
        "",
        "The same runtime over a Dreamer about as costly as the Refiner (the tiny recipe before issue 22: "
        "`dreamer_width=192, dreamer_depth=4, dreamer_steps=4`):",
        "",
        *_placement_table(results["inference_heavy_dreamer"]),
        "",
    ]
    lines += [
        "## Chunk-boundary smoothing options",
        "",
        "Recorded Stack Cup action chunks (K = 32), each perturbed by its own offset (0.02 rad std: "
        "chunks of a stochastic policy disagree), executed one step per chunk as the runtime does; "
        "ground truth = the recorded actions.",
        "",
        "| crossfade steps | largest jump at a boundary, rad | mean jump, rad | mean error, rad |",
        "|---|---|---|---|",
        *[
            f"| {k} | {v['max_jump']:.4f} | {v['mean_jump']:.4f} | {v['mean_error']:.4f} |"
            for k, v in results["chunk_smoothing"].items()
        ],
        "",
    ]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


def _summarize(lat: dict, delta_t: int) -> dict:
    """The placements' figures with the paper's amortized ratio (from the synchronous run's T_D, T_R)
    and the fastest asynchronous placement's measured ratio."""
    sync = lat["sync"]
    best = min((k for k in lat if k != "sync"), key=lambda k: lat[k]["wall_per_step_s"])
    sync_latency = sync["dreamer_s"] + sync["refiner_s"]
    amortized = (sync["dreamer_s"] + delta_t * sync["refiner_s"]) / delta_t
    return lat | {
        "sync_latency_s": sync_latency,
        "amortized_s": amortized,
        "ratio_amortized_over_sync": amortized / sync_latency,
        "ratio_wall_async_over_sync": lat[best]["wall_per_step_s"] / sync["wall_per_step_s"],
        "fastest_async": best,
        "delta_t": delta_t,
    }


def _placement_table(inf: dict) -> list[str]:
    sync = inf["sync"]
    rows = [
        "| placement | wall per step, ms | / synchronous | Dreamer T_D, ms | Refiner T_R, ms |",
        "|---|---|---|---|---|",
    ]
    for k in _placements():
        v = inf[k]
        rows.append(
            f"| {k} | {v['wall_per_step_s'] * 1e3:.1f} | "
            f"{v['wall_per_step_s'] / sync['wall_per_step_s']:.2f} "
            f"| {v['dreamer_s'] * 1e3:.1f} | {v['refiner_s'] * 1e3:.1f} |"
        )
    rows.append(
        f"\nFormula (T_D + {inf['delta_t']} T_R) / {inf['delta_t']} over T_D + T_R: "
        f"{inf['ratio_amortized_over_sync']:.2f}; measured, fastest placement ({inf['fastest_async']}): "
        f"**{inf['ratio_wall_async_over_sync']:.2f}**."
    )
    return rows


def _placements() -> dict:
    from lima.runtime import RuntimeThreads

    return {
        "sync": (False, RuntimeThreads(refiner=2)),
        "PyTorch's defaults": (True, RuntimeThreads()),
        "Refiner 1, Dreamer 1": (True, RuntimeThreads(dreamer=1, refiner=1)),
        "Refiner 2, Dreamer 1": (True, RuntimeThreads(dreamer=1, refiner=2)),
        "Refiner 1, Dreamer 1 at nice +10": (True, RuntimeThreads(dreamer=1, refiner=1, dreamer_nice=10)),
        "Refiner 2, Dreamer 1 at nice +10": (True, RuntimeThreads(dreamer=1, refiner=2, dreamer_nice=10)),
    }


def _inference(run: Path, act_steps: int, rounds: int) -> dict:
    """Each thread placement's wall time per step (and its T_D, T_R), interleaved over ``rounds``."""
    from lima.policy import Policy
    from robots.sim_rig import SimRig

    per: dict[str, list[dict]] = {}
    with SimRig(image_size=(128, 128)) as rig:
        obs = rig.reset(0)
        for _ in range(rounds):
            for name, (asynchronous, threads) in _placements().items():
                torch.set_num_threads(2)  # each placement starts from a fresh process's setting
                policy = Policy.load(run, instruction="stack", asynchronous=asynchronous, threads=threads)
                policy.act(obs)  # warm-up
                policy.reset()
                times = []
                for _ in range(act_steps):
                    t = time.perf_counter()
                    policy.act(obs)
                    times.append(time.perf_counter() - t)
                st = policy.runtime.stats
                per.setdefault(name, []).append({
                    "wall_per_step_s": statistics.mean(times),
                    "dreamer_s": statistics.median(st.dreamer_s),
                    "refiner_s": statistics.median(st.refiner_s),
                    "amortized_s": st.amortized_latency_s(policy.config.delta_t),
                    "dreamer_calls": len(st.dreamer_started_at),
                })  # fmt: skip
                policy.close()
    return {
        name: {key: statistics.median(r[key] for r in runs) for key in runs[0]} | {"rounds": runs}
        for name, runs in per.items()
    }


def _smoothing_options(episodes: Path) -> dict:
    """Boundary jumps and tracking error of the Policy's crossfade, for 0, 2, 4 and 8 blended steps."""
    from lima.chunk_blend import ChunkBlender
    from recorder.episode_file import load_episode

    actions = load_episode(sorted(episodes.glob("episode_*.h5"))[0], images=False)["action"]
    rng = np.random.default_rng(0)
    out = {}
    for blend in (0, 2, 4, 8):
        blender = ChunkBlender(blend, fps=30.0)
        executed = []
        for t in range(len(actions) - 33):
            chunk = actions[t : t + 32] + rng.normal(0, 0.02, (1, 56))  # one offset per chunk
            executed.append(blender(chunk, t / 30.0)[0])  # one step executed per chunk
        ex = np.array(executed)
        jumps = np.abs(np.diff(ex, axis=0)).max(axis=1)
        out[str(blend)] = {
            "max_jump": float(jumps.max()),
            "mean_jump": float(jumps.mean()),
            "mean_error": float(np.abs(ex - actions[: len(ex)]).mean()),
        }
    return out


if __name__ == "__main__":
    main()
