"""Control with perfect perception: one trained run handed the simulator's true object positions, rolled
out under several chunk executions, and where its cup arrives over the blue one.

    python -m benchmarks.bench_execution_truth --run runs/sc/pq_fast/runs/regression_objects_teacher \
        --out runs/sc/exec_truth --trials 20 --eval-seed 23000 --executions ens0.01 ens-0.1 ens0.1 ens0.3 1 \
        --demos runs/sc/train_big --results benchmarks/results/execution_truth_stack_cup

With the truth handed in, what a run still fails is its control (``bench_readout_oracle``). A head that
sees the views only through its object read-out (``objects_only``) then reads no images
(``RegressionPolicy.blind_with_objects``): the evaluator renders nothing, and the trials are the same, bit
for bit, as with the cameras rendered, about six times faster. That makes executions cheap to compare.

Per execution (``N`` actions of each chunk before the next, or ``ensM``: a chunk every step, temporally
ensembled with weights exp(-M i) from the oldest), the table gives SR and the stages, the trials' mean
closest offset of the cups' axes, and the arrival clearance (:mod:`workflows.stack_cup_grasps`): how far
the red cup's bottom was above the blue cup's rim when the axes first came within 2 cm, for the trials
that stacked and those that did not; ``--demos`` adds the recorded demonstrations' figure.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np


def _args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, required=True, help="a regression run with objects_only")
    ap.add_argument("--out", type=Path, required=True, help="evaluation reports, one folder per execution")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--eval-seed", type=int, default=23000, help="trial i on seed S + i")
    ap.add_argument("--executions", nargs="+", default=["ens0.01"], help="N or ensM, a row each")
    ap.add_argument("--demos", type=Path, default=None, help="recorded episodes: their arrival clearance")
    ap.add_argument("--results", type=Path, default=None, help="write <results>.md / .json")
    ap.add_argument("--reuse", action="store_true", help="executions whose report exists are read, not rerun")
    return ap.parse_args()


def _clearances(grasps, success: dict[str, bool]) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"stacked": [], "failed": []}
    for g in grasps:
        if g.arrive_clearance_cm is not None:
            out["stacked" if success[g.name] else "failed"].append(g.arrive_clearance_cm)
    return out


def main() -> None:
    args = _args()
    from lima.policy import load_policy
    from workflows.chunk_execution import parse_execution
    from workflows.eval_policies import RegressionEvalPolicy
    from workflows.evaluate import EvalConfig, evaluate
    from workflows.machine import summary
    from workflows.stack_cup_grasps import demo_grasps, trial_grasps

    probe = load_policy(args.run)
    blind = getattr(probe, "blind_with_objects", False)
    probe.close()
    if not blind:
        raise SystemExit(f"{args.run}: not a regression head that sees the views only through its read-out")
    rows = []
    for spec in args.executions:
        steps, m = parse_execution(spec)
        cfg = EvalConfig(task="stack_cup", trials=args.trials, seed=args.eval_seed, execute_steps=steps,
                         ensemble=m, image_size=128, video_trials=0)  # fmt: skip
        report_dir = args.out / spec
        if args.reuse and (report_dir / "report.json").is_file():
            report = json.loads((report_dir / "report.json").read_text())
        else:
            report = evaluate(
                lambda rig: RegressionEvalPolicy(args.run, oracle=rig), report_dir, cfg
            ).to_json()
        success = {f"trial_{t['trial']:03d}": t["success"] for t in report["trials"]}
        _, grasps = trial_grasps(report_dir, open_below=6.0)
        closest = [t["measures"].get("cup_offset_m_min", np.nan) for t in report["trials"]]
        rows.append({"execution": spec, "summary": report["summary"],
                     "closest_offset_cm_mean": 100 * float(np.nanmean(closest)),
                     "arrive_clearance_cm": _clearances(grasps, success)})  # fmt: skip
        print(f"[exec] {spec}: SR {report['summary']['SR']:.2f}", flush=True)
    demos = None
    if args.demos is not None:
        c = [g.arrive_clearance_cm for g in demo_grasps(args.demos, 6.0) if g.arrive_clearance_cm is not None]
        demos = {"episodes": len(c), "arrive_clearance_cm": c}
    result = {"command": "python -m benchmarks.bench_execution_truth " + shlex.join(sys.argv[1:]),
              "machine": summary(), "run": str(args.run), "rows": rows, "demos": demos}  # fmt: skip
    if args.results is not None:
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
        args.results.with_suffix(".md").write_text(_markdown(result, args))
    print(_markdown(result, args))


def _median(v: list[float]) -> str:
    return f"{np.median(v):.1f} ({len(v)})" if v else "-"


def _markdown(result: dict, args) -> str:
    m = result["machine"]
    lines = [
        "# Control with the true object positions: chunk executions on `stack_cup` (simulation)",
        "",
        f"Machine: {m}.",
        f"Command: `{result['command']}`",
        f"Run: `{result['run']}`, handed the simulator's true positions at every call (no images read). "
        f"Trials: {args.trials} per row on seeds {args.eval_seed}..{args.eval_seed + args.trials - 1}.",
        "",
    ]
    stages = list(result["rows"][0]["summary"]["stage_rates"]) if result["rows"] else []
    head = ["SR", *(f"P{i + 1} {s}" for i, s in enumerate(stages)), "closest offset (cm)",
            "arrival clearance, stacked (cm)", "arrival clearance, failed (cm)"]  # fmt: skip
    lines += ["| execution | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for r in result["rows"]:
        s, n = r["summary"], args.trials
        cells = [f"{round(s['SR'] * n)}/{n}", *(f"{round(s['stage_rates'][k] * n)}/{n}" for k in stages)]
        c = r["arrive_clearance_cm"]
        cells += [f"{r['closest_offset_cm_mean']:.2f}", _median(c["stacked"]), _median(c["failed"])]
        lines.append(f"| {r['execution']} | " + " | ".join(cells) + " |")
    if result["demos"]:
        d = result["demos"]["arrive_clearance_cm"]
        lines += ["", f"Demonstrations ({args.demos}): arrival clearance median {np.median(d):.1f} cm "
                  f"(10th percentile {np.percentile(d, 10):.1f}) over {len(d)} episodes."]  # fmt: skip
    lines += [
        "",
        "Execution: N actions of each chunk before the policy is asked again; ensM: a chunk every step, the "
        "running chunks ensembled with weights exp(-M i), i = 0 the oldest (M < 0 favours the newest). "
        "Arrival clearance: the red cup's bottom above the blue cup's rim when the cups' axes first came "
        "within 2 cm after the lift, median over the trials that stacked and that failed (count in brackets; "
        "a trial that never came that close has none).",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
