"""One trained LiMA run under different inference settings, in the same closed-loop harness.

    .venv/bin/python -m benchmarks.bench_lima_inference --run runs/pq/lima_lag3/run \\
        --variants trained,deterministic --trials 20 --out runs/pq/lima_lag3/inference

Variants (``Policy`` overrides, nothing retrained): ``trained`` = as trained (bridge sampling noise 1,
asynchronous runtime); ``deterministic`` = sampling noise 0; ``deterministic_sync`` = noise 0 and the
Dreamer on every Refiner call (fresh intents). Besides SR, PSR and the stages the table gives how close the
trials came (Stack Cup: the red cup's highest lift and its closest and final offset from the blue cup's
axis) and how much the commanded right-arm targets move per step. Results:
``benchmarks/results/<name>.md`` / ``.json`` with the machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

VARIANTS = {
    "trained": {},
    "deterministic": {"sampling_noise": 0.0},
    "deterministic_sync": {"sampling_noise": 0.0, "asynchronous": False},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, required=True, help="a lima train run folder")
    ap.add_argument("--variants", default="trained,deterministic", help=f"comma list of {sorted(VARIANTS)}")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True, help="folder for the evaluation reports")
    ap.add_argument("--results", type=Path, default=Path("benchmarks/results/lima_inference"))
    a = ap.parse_args()
    names = [v.strip() for v in a.variants.split(",") if v.strip()]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variants {unknown}; choose from {sorted(VARIANTS)}")

    from workflows.eval_policies import LimaEvalPolicy
    from workflows.evaluate import EvalConfig, evaluate
    from workflows.machine import describe

    ec = EvalConfig(task="stack_cup", trials=a.trials, seed=a.seed, max_seconds=25.0, image_size=128,
                    video_trials=1)  # fmt: skip
    rows = {}
    for name in names:
        report = evaluate(lambda rig, kw=VARIANTS[name]: LimaEvalPolicy(a.run, **kw), a.out / name, ec)
        rows[name] = report.to_json()["summary"]
    result = {"machine": describe(), "run": str(a.run), "eval": dataclasses.asdict(ec),
              "variants": {n: VARIANTS[n] for n in names}, "summary": rows}  # fmt: skip
    a.results.parent.mkdir(parents=True, exist_ok=True)
    a.results.with_suffix(".json").write_text(json.dumps(result, indent=2, default=str))
    machine = result["machine"]
    lines = [
        f"# LiMA inference settings on `stack_cup`: {a.run}",
        "",
        f"Machine: {machine['cpu']}, {machine['logical_cpus']} logical CPUs; Python {machine['python']}, "
        f"torch {machine.get('torch', '?')}, MuJoCo {machine.get('mujoco', '?')}.",
        f"Evaluation: {a.trials} trials on seeds {a.seed}..{a.seed + a.trials - 1}, 25 s limit, 8 actions "
        "executed per chunk.",
        f"Command: `python -m benchmarks.bench_lima_inference --run {a.run} --variants {','.join(names)} "
        f"--trials {a.trials} --seed {a.seed} --out {a.out} --results {a.results}`",
        "",
        "| Variant | SR | PSR | P1 grasp_cup | P2 stack_cup | red cup highest (cm) | closest offset (cm) "
        "| final offset (cm) | arm target step (mrad) | Time (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in rows.items():
        m, st = s["measures_mean"], s["stage_rates"]
        lines.append(
            f"| {name} | {100 * s['SR']:.0f}% | {100 * s['PSR']:.1f}% | {100 * st['grasp_cup']:.0f}% "
            f"| {100 * st['stack_cup']:.0f}% | {100 * m['red_height_m_max']:.1f} "
            f"| {100 * m['cup_offset_m_min']:.1f} "
            f"| {100 * m['cup_offset_m_final']:.1f} | {1000 * m['right_arm_target_step_rad']:.1f} "
            f"| {s['inference_time_ms']:.1f} |"
        )
    lines += [
        "",
        "Measures are means over the trials. Red cup highest: its bottom above the table (P1 needs 2 cm; to "
        "pass over the blue cup's rim it must clear 8.5 cm). Offsets: horizontal, from the blue cup's axis "
        "(P2 needs 1.5 cm; side by side the two cups are about 6 cm apart). Arm target step: mean "
        "|target change| per control step over the right arm's 6 joints.",
        "",
    ]
    a.results.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
