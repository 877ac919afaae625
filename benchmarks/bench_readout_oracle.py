"""How much of a policy's closed-loop failure is perception: the same trained run (a regression head or
a LiMA chunk Refiner with an object read-out) rolled out with its own object read-out, and with the
simulator's true object positions in its place.

    python -m benchmarks.bench_readout_oracle --run runs/sc/pq_fast/runs/regression_objects \\
        --out runs/sc/oracle --trials 20 --eval-seed 22000 --ensemble 0.01 \\
        --results benchmarks/results/readout_oracle_stack_cup

A head trained with ``object_aux`` and ``objects_only`` sees the views only through its read-out of the
objects' positions (and, with ``object_offsets``, their offsets to the right wrist); LiMA's chunk
Refiner reads them beside its view features. The rows use the same weights, the same trial seeds and
the same execution; the only difference is where those positions come from. The gap between the rows is
what perfect perception would buy this run; what the oracle row still fails is its control. ``--hold``
adds a row that needs no truth: the named objects stay where the trial's first read-out placed them
(:mod:`lima.held_objects`).

With its own read-out the rollout also records, at every call, how far the read-out's positions are from
the truth (horizontal, cm): over all calls, and over the calls while the first object (the one the task
moves: Stack Cup's red cup) is lifted more than 3 cm above where the trial started it, at each trial's
first call (what a hold keeps) and over the approach: the second before the lifted first object first
comes within 5 cm of the second one. The relative error (first object minus second) is what placing one
on the other depends on.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections import deque
from pathlib import Path

import numpy as np

from robots.sim_rig import SimRig
from workflows.eval_policies import LimaEvalPolicy, RegressionEvalPolicy
from workflows.eval_policy import EvalPolicy

LIFTED_M = 0.03  # the first object this far above its start: carried (or placed)
# the approach: the calls before the carried object first comes this close (horizontally) to the other
# one. The errors over every call are dominated by what follows a failure (a tipped or knocked cup, which
# no demonstration shows); what placing depends on is the read-out while the cup is brought over.
NEAR_M = 0.05
APPROACH_CALLS = 30  # 1 s at 30 Hz with a chunk every step


def _trained(run: Path, **kw):
    """The evaluation policy of a ``lima train`` run, regression head or LiMA, by its saved config."""
    config = json.loads((run / "checkpoints" / "last" / "config.json").read_text())
    return (
        RegressionEvalPolicy(run, **kw) if config.get("model") == "regression" else LimaEvalPolicy(run, **kw)
    )


class _ReadoutWatch(EvalPolicy):
    """A run with its own read-out, recording the read-out's error against the rig's truth."""

    def __init__(self, inner, rig: SimRig):
        self.inner, self.rig, self.name = inner, rig, inner.name
        inner.policy.keep_readout = True
        self.errors: dict[str, list[np.ndarray]] = {"all": [], "lifted": [], "first": [], "approach": []}
        self._start_z: float | None = None
        self._recent: deque[np.ndarray] = deque(maxlen=APPROACH_CALLS)
        self._near = False

    def reset(self, seed: int, instruction: str) -> None:
        self.inner.reset(seed, instruction)
        self._start_z = None
        self._recent.clear()
        self._near = False

    def timing(self) -> dict[str, float]:
        return self.inner.timing()

    def close(self) -> None:
        self.inner.close()

    def act(self, observation) -> np.ndarray:
        chunk = self.inner.act(observation)
        truth = np.stack([p[:3] for p in self.rig.object_poses().values()])  # (n, 3)
        read = self.inner.policy.last_readout[: truth.size].reshape(truth.shape)  # the positions, not offsets
        first_call = self._start_z is None
        if first_call:
            self._start_z = float(truth[0, 2])
        err = [np.hypot(*(read[i, :2] - truth[i, :2])) for i in range(len(truth))]
        if len(truth) >= 2:
            err.append(np.hypot(*((read[0, :2] - read[1, :2]) - (truth[0, :2] - truth[1, :2]))))
        row = 100 * np.asarray(err)  # cm
        self.errors["all"].append(row)
        if first_call:
            self.errors["first"].append(row)
        lifted = truth[0, 2] - self._start_z > LIFTED_M
        if lifted:
            self.errors["lifted"].append(row)
        self._recent.append(row)
        near = len(truth) >= 2 and np.hypot(*(truth[0, :2] - truth[1, :2])) < NEAR_M
        if lifted and near and not self._near:  # the first time it comes over the other: the approach
            self._near = True
            self.errors["approach"].extend(self._recent)
        return chunk


def _readout_stats(errors: dict[str, list[np.ndarray]]) -> dict:
    """Mean and 90th percentile of each column of the recorded read-out errors, cm."""
    out = {}
    for k, v in errors.items():
        if v:
            v = np.asarray(v)
            out[k] = {"calls": len(v), "mean_cm": v.mean(0).round(3).tolist(),
                      "p90_cm": np.percentile(v, 90, 0).round(3).tolist()}  # fmt: skip
    return out


def _closest_offsets(report_dir: Path) -> list[float]:
    report = json.loads((report_dir / "report.json").read_text())
    return [t["measures"].get("cup_offset_m_min", float("nan")) * 100 for t in report["trials"]]


def _args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, required=True, help="a run trained with object_aux")
    ap.add_argument("--out", type=Path, required=True, help="evaluation reports")
    ap.add_argument("--task", default="stack_cup")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--eval-seed", type=int, default=22000)
    ap.add_argument(
        "--ensemble", type=float, default=0.01,
        help="temporal ensembling weight m (a chunk every step); --execution names any execution",
    )  # fmt: skip
    ap.add_argument(
        "--execution", default=None,
        help="N (N actions per chunk) or ensM (a chunk every step, ensembled with weight M); "
        "default: ens<--ensemble>",
    )  # fmt: skip
    ap.add_argument(
        "--hold", nargs="*", default=[], metavar="OBJECT",
        help="also a row with these objects held where the trial's first read-out placed them "
        "(RegressionPolicy.hold_objects), e.g. cup_blue",
    )  # fmt: skip
    ap.add_argument(
        "--rows", nargs="+", default=["own", "held", "true"], choices=["own", "held", "true"],
        help="which rows to roll out (held: only with --hold)",
    )  # fmt: skip
    ap.add_argument("--results", type=Path, default=None, help="write <results>.md / .json")
    ap.add_argument("--reuse", action="store_true", help="rows whose report exists are read, not rerun")
    args = ap.parse_args()
    args.execution = args.execution or f"ens{args.ensemble:g}"
    return args


def main() -> None:
    args = _args()
    from workflows.chunk_execution import parse_execution
    from workflows.evaluate import EvalConfig, evaluate
    from workflows.machine import summary

    execute_steps, ensemble = parse_execution(args.execution)
    cfg = EvalConfig(task=args.task, trials=args.trials, seed=args.eval_seed, execute_steps=execute_steps,
                     ensemble=ensemble, image_size=128, video_trials=1)  # fmt: skip
    rows, watch = [], {}

    def own(rig: SimRig) -> EvalPolicy:
        watch["policy"] = _ReadoutWatch(_trained(args.run), rig)
        return watch["policy"]

    def held(rig: SimRig) -> EvalPolicy:
        names = list(rig.object_poses())  # the recorded order
        unknown = sorted(set(args.hold) - set(names))
        if unknown:
            raise SystemExit(f"--hold {unknown}: the task's objects are {names}")
        return _trained(args.run, hold=tuple(names.index(n) for n in args.hold))

    variants = [("own", "own read-out", own)]
    if args.hold:
        variants.append(("held", f"own read-out, {' '.join(args.hold)} held", held))
    variants.append(("true", "true positions", lambda rig: _trained(args.run, oracle=rig)))
    variants = [(label, make) for row, label, make in variants if row in args.rows]
    if not variants:
        raise SystemExit(f"--rows {args.rows}: nothing to roll out (a held row needs --hold)")
    readout = None
    for label, make in variants:
        report_dir = args.out / label.replace(" ", "_").replace(",", "")
        if args.reuse and (report_dir / "report.json").is_file():
            summ = json.loads((report_dir / "report.json").read_text())["summary"]
        else:
            summ = evaluate(make, report_dir, cfg).to_json()["summary"]
        if make is own:
            saved = report_dir / "readout_error.json"
            if "policy" in watch:
                saved.write_text(json.dumps(_readout_stats(watch["policy"].errors), indent=2) + "\n")
            readout = json.loads(saved.read_text()) if saved.is_file() else None  # a reused report
        offsets = _closest_offsets(report_dir)
        rows.append({"objects": label, **summ, "closest_offset_cm_mean": float(np.nanmean(offsets))})
        print(f"[oracle] {label}: {summ}", flush=True)
    result = {
        "command": "python -m benchmarks.bench_readout_oracle " + shlex.join(sys.argv[1:]),
        "machine": summary(),
        "rows": rows,
        "readout_error": readout,
        "readout_columns": "first object, second object, first minus second (horizontal, cm)",
    }
    print(json.dumps(result, indent=1))
    if args.results is not None:
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
        args.results.with_suffix(".md").write_text(_markdown(result, args))


def _execution_text(args) -> str:
    from workflows.chunk_execution import parse_execution

    steps, m = parse_execution(args.execution)
    if m is None:
        return f"{steps} action{'s' if steps > 1 else ''} of each chunk before the next"
    return f"a chunk every step, temporally ensembled (m = {m:g})"


def _markdown(result: dict, args) -> str:
    lines = [
        f"# Perception or control: a run with its object read-out and with the true positions, "
        f"on `{args.task}` (simulation)",
        "",
        f"Machine: {result['machine']}.",
        f"Command: `{result['command']}`",
        f"Run: `{args.run}`. Trials: {args.trials} on seeds {args.eval_seed}.., {_execution_text(args)}.",
        "",
    ]
    stages = list(result["rows"][0]["stage_rates"])
    head = [
        "SR",
        "PSR",
        *(f"P{i + 1} {s}" for i, s in enumerate(stages)),
        "closest offset (cm)",
        "inference (ms)",
    ]
    lines += ["| objects | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for r in result["rows"]:
        n = r["trials"]
        cells = [f"{round(r['SR'] * n)}/{n}", f"{100 * r['PSR']:.1f}%"]
        cells += [f"{round(r['stage_rates'][s] * n)}/{n}" for s in stages]
        cells += [f"{r['closest_offset_cm_mean']:.2f}", f"{r['inference_time_ms']:.0f}"]
        lines.append(f"| {r['objects']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Closest offset: the trials' mean closest horizontal offset of the cups' axes (P2 needs 1.5 cm).",
        "",
        "The read-out's error in closed loop (the own read-out row), horizontal, cm, mean (p90):",
        "",
        "| calls | n | first object | second object | first minus second |",
        "|---|---|---|---|---|",
    ]
    names = {
        "all": "every call",
        "lifted": f"first object lifted > {100 * LIFTED_M:.0f} cm",
        "first": "each trial's first call",
        "approach": f"the {APPROACH_CALLS} calls before the first object, lifted, first comes within "
        f"{100 * NEAR_M:.0f} cm of the second",
    }
    if result["readout_error"] is None:
        lines.append("| not recorded: the own read-out row was reused or not rolled out | | | | |")
    for k, v in (result["readout_error"] or {}).items():
        cells = [f"{m:.2f} ({p:.2f})" for m, p in zip(v["mean_cm"], v["p90_cm"], strict=True)]
        lines.append(f"| {names[k]} | {v['calls']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
