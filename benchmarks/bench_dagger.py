"""DAgger rounds in simulation: does data from the policy's own states close the open-loop/closed-loop gap?

    python -m benchmarks.bench_dagger --demos runs/sc/train --heldout runs/sc/heldout \\
        --start-policy runs/sc/bench/runs/regression --tokenizer-from runs/sc/tok --out runs/sc/dagger \\
        --rounds 2 --takeovers 60 --budget-minutes 14 --trials 20 --eval-seed 21000

Behaviour cloning fits the demonstrations' states; closed loop, a policy a centimetre off drifts into
states no demonstration holds (the policy-quality table: the regression head fits held-out episodes to
1.2 cm open loop, yet never stacks). Each round here is HG-DAgger's (``lima takeover``): the current
policy drives each episode for a random time, the task's scripted expert takes the robot over as the
policy left it and finishes, and only the frames the expert drove are labels. Corrections the expert
finished with success join the training folder (hard links: the demonstrations, then every round's
kept corrections); the next policy trains from scratch on it for the same wall-clock minutes of
optimizer steps (``TrainConfig.budget_includes_setup=False``: encoding the new views comes first),
adopting the same frozen tokenizer (views it already encoded are copied, not encoded again), and is measured
open loop (training and held-out episodes) and closed loop (the same trial seeds every round).

Round 0 is the start policy as given, evaluated on the same seeds. The recording runs ``--jobs``
``lima takeover`` processes over consecutive seed ranges; nothing else runs beside a timed training.
Results: ``benchmarks/results/dagger_<task>.md`` / ``.json`` (``--results``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--demos", type=Path, required=True, help="the demonstrations every round trains on")
    ap.add_argument("--heldout", type=Path, default=None, help="episodes never trained on: open-loop fit")
    ap.add_argument("--start-policy", type=Path, required=True, help="round 0's policy (a run folder)")
    ap.add_argument("--tokenizer-from", type=Path, required=True, metavar="RUN", help="frozen tokenizer")
    ap.add_argument("--out", type=Path, required=True, help="corrections, training folders, runs, reports")
    ap.add_argument("--task", default="stack_cup")
    ap.add_argument(
        "--preset", default="regression",
        help="what each round trains: a lima train preset or a variant of bench_policy_quality "
        "(e.g. lima_chunk_mlp_objects_teacher)",
    )  # fmt: skip
    ap.add_argument(
        "--schedule", default="paper", choices=["paper", "budget"],
        help="the lr schedule (budget: a cosine over --budget-minutes, as bench_policy_quality --schedule)",
    )  # fmt: skip
    ap.add_argument(
        "--ensemble", type=float, default=None, metavar="M",
        help="a chunk every step, temporally ensembled (weights exp(-M i)), in the takeovers and the trials",
    )  # fmt: skip
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument(
        "--takeovers", type=int, nargs="+", default=[60],
        help="corrections recorded in each round (the last number repeats for later rounds)",
    )  # fmt: skip
    ap.add_argument("--takeover-seed", type=int, default=5000, help="round r records on seeds S + 1000 r + i")
    ap.add_argument("--policy-seconds", type=float, nargs=2, default=(4.0, 16.0), metavar=("LO", "HI"))
    ap.add_argument("--cue-seconds", type=float, default=None, metavar="S",
                    help="as lima takeover --cue-seconds (default: off)")  # fmt: skip
    ap.add_argument("--jobs", type=int, default=2, help="lima takeover processes in parallel")
    ap.add_argument("--budget-minutes", type=float, default=14.0, help="training wall clock per round")
    ap.add_argument("--max-steps", type=int, default=100_000, help="upper bound on optimizer steps")
    ap.add_argument(
        "--correction-weight", type=float, default=1.0, metavar="W",
        help="the corrections' windows drawn W times as often as the demonstrations' (TrainConfig."
        "episode_weights) in the rounds this run trains",
    )  # fmt: skip
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--eval-seed", type=int, default=21000, help="trial i on seed S + i, every round")
    ap.add_argument("--max-seconds", type=float, default=25.0, help="simulated time limit per trial")
    ap.add_argument("--open-loop-samples", type=int, default=64)
    ap.add_argument("--results", type=Path, default=None, help="results stem")
    ap.add_argument("--reuse", action="store_true", help="keep rounds already trained and evaluated")
    args = ap.parse_args()
    if args.results is None:
        args.results = Path("benchmarks/results") / f"dagger_{args.task}"

    from workflows.evaluate import EvalConfig
    from workflows.machine import describe

    ec = EvalConfig(task=args.task, trials=args.trials, seed=args.eval_seed, max_seconds=args.max_seconds,
                    image_size=128, video_trials=1)  # fmt: skip
    if args.ensemble is not None:
        ec = dataclasses.replace(ec, execute_steps=1, ensemble=args.ensemble)
    _config(args.preset)  # an unknown name fails before any recording
    demos = sorted(args.demos.glob("episode_*.h5"))
    if not demos:
        sys.exit(f"no episodes in {args.demos}")
    doc_path = args.results.with_suffix(".json")
    rows: list[dict] = []
    kept: list[Path] = []  # every round's successful corrections so far
    policy = args.start_policy
    for r in range(args.rounds + 1):
        row: dict = {"round": r, "policy": str(policy), "demos": len(demos), "corrections": len(kept)}
        data = args.demos
        if r > 0:  # record corrections with the previous round's policy, then train on everything
            policy, data = _new_round(args, r, policy, demos, kept, row)
        _measure(args, r, Path(policy), data, ec, row)
        rows.append(row)
        s = row["summary"]
        print(f"[dagger] round {r}: {len(kept)} corrections, SR {s['SR']:.2f} PSR {s['PSR']:.2f}", flush=True)
        _write(args, rows, describe(), ec, doc_path)


def _new_round(
    args, r: int, policy: Path, demos: list[Path], kept: list[Path], row: dict
) -> tuple[Path, Path]:
    """Round ``r``: corrections recorded with ``policy`` (the successful ones added to ``kept``), then a
    fresh run trained on the demonstrations and every kept correction. Returns (the run, its data)."""
    from lima.trainer import TrainConfig, train
    from recorder.episode_file import inspect_episode

    rec_dir = args.out / "corrections" / f"round{r}"
    t0 = time.perf_counter()
    n = args.takeovers[min(r, len(args.takeovers)) - 1]
    recorded = _record(args, policy, rec_dir, args.takeover_seed + 1000 * (r - 1), n)
    row["record_minutes"] = (time.perf_counter() - t0) / 60
    good = [p for p in recorded if inspect_episode(p).success]
    row |= {"recorded": len(recorded), "kept": len(good)}
    kept += good
    data = _training_folder(args.out / "data" / f"round{r}", demos, kept)
    row["corrections"] = len(kept)
    run = args.out / "runs" / f"round{r}"
    tc = TrainConfig(
        steps=args.max_steps, warmup_steps=100, decay_steps=10 * args.max_steps,
        checkpoint_every=args.max_steps, max_minutes=args.budget_minutes,
        budget_includes_setup=False, tokenizer_from=str(args.tokenizer_from), schedule=args.schedule,
        episode_weights=(("episode_fix_*", args.correction_weight),) if args.correction_weight != 1 else (),
    )  # fmt: skip
    timing = run / "bench_train_minutes.json"
    if not (args.reuse and (run / "history.json").is_file()):
        t0 = time.perf_counter()
        train(data, run, _config(args.preset), tc, progress=False)
        timing.write_text(json.dumps({"train_minutes": (time.perf_counter() - t0) / 60}))
    if timing.is_file():  # set-up (encoding the new episodes' views) included
        row["train_minutes"] = json.loads(timing.read_text())["train_minutes"]
    return run, data


def _config(name: str):
    """The configuration ``name`` trains: a variant of the policy-quality benchmark or a preset."""
    from benchmarks.bench_policy_quality import REGRESSION_VARIANTS, VARIANTS
    from lima.configuration_lima import preset
    from lima.configuration_regression import RegressionConfig
    from lima.trainer import resolve_preset
    from robots.errors import ConfigError

    if name in REGRESSION_VARIANTS:
        return RegressionConfig(**REGRESSION_VARIANTS[name])
    if name in VARIANTS:
        return preset("tiny", **VARIANTS[name])
    try:
        return resolve_preset(name)
    except ConfigError as err:
        variants = ", ".join(sorted(set(VARIANTS) | set(REGRESSION_VARIANTS)))
        raise SystemExit(f"--preset {name!r}: {err}; or a policy-quality variant: {variants}") from None


def _measure(args, r: int, policy: Path, data: Path, ec, row: dict) -> None:
    """Round ``r``'s policy: its training facts, open-loop fit and closed-loop summary, into ``row``."""
    from workflows.eval_policies import choose_policy
    from workflows.evaluate import evaluate
    from workflows.open_loop import open_loop_check

    hist = json.loads((policy / "history.json").read_text())
    row["train_steps"] = int(hist[-1]["step"])
    state = json.loads((policy / "checkpoints" / "last" / "state.json").read_text())
    # what the run was trained with, read from the run (a reused round keeps its own)
    row["episode_weights"] = state.get("episode_weights", [])
    rates = [h["samples_per_s"] for h in hist[1:] if "samples_per_s" in h]
    row["samples_per_s"] = sum(rates) / len(rates) if rates else None
    for name, folder in (("train", data), ("heldout", args.heldout)):
        if folder is not None:
            rep = open_loop_check(policy, folder, samples=args.open_loop_samples, seed=0)
            row[f"open_loop_{name}"] = {"right_wrist_cm": rep.wrist_error_cm["right"],
                                        "hold_right_wrist_cm": rep.wrist_hold_cm["right"]}  # fmt: skip
    report_dir = args.out / "eval" / f"round{r}"
    if args.reuse and (report_dir / "report.json").is_file():
        report = json.loads((report_dir / "report.json").read_text())
    else:
        report = evaluate(choose_policy(str(policy), args.task).make, report_dir, ec).to_json()
    row["summary"] = report["summary"]
    row["row_policy"] = report["policy"]


def _record(args, policy: Path, out: Path, seed: int, total: int) -> list[Path]:
    """``total`` corrections by ``args.jobs`` ``lima takeover`` processes over consecutive seeds; the
    episode files, in seed order (a round already recorded in ``out`` is kept)."""
    done = sorted(out.glob("job*/episode_*.h5"))
    if len(done) >= total:
        return done
    per = -(-total // args.jobs)
    procs = []
    for j in range(args.jobs):
        n = min(per, total - j * per)
        if n <= 0:
            continue
        cmd = [sys.executable, "-m", "workflows.lima_cli", "takeover", "--policy", str(policy),
               "--task", args.task,
               "--episodes", str(n), "--seed", str(seed + j * per), "--out", str(out / f"job{j}"),
               "--policy-seconds", *map(str, args.policy_seconds), "--max-seconds", "40",
               "--disturbances", "human"]  # fmt: skip
        if args.cue_seconds is not None:
            cmd += ["--cue-seconds", str(args.cue_seconds)]
        if args.ensemble is not None:
            cmd += ["--ensemble", str(args.ensemble)]
        out.mkdir(parents=True, exist_ok=True)
        log = open(out.parent / f"{out.name}_job{j}.log", "w")  # closed after the process ends
        env = os.environ | {"OMP_NUM_THREADS": "1"}  # one core each: the jobs share the machine
        procs.append((subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log))
    for p, log in procs:
        code = p.wait()
        log.close()
        if code != 0:
            sys.exit(f"lima takeover failed ({code}); see {log.name}")
    return sorted(out.glob("job*/episode_*.h5"))


def _training_folder(folder: Path, demos: list[Path], corrections: list[Path]) -> Path:
    """A folder of hard links: ``episode_demo_*`` for the demonstrations, ``episode_fix_*`` for the
    corrections (named by their round and job so that they never collide)."""
    folder.mkdir(parents=True, exist_ok=True)
    for p in folder.glob("episode_*.h5"):
        p.unlink()
    for i, p in enumerate(demos):
        (folder / f"episode_demo_{i:06d}.h5").hardlink_to(p)
    for p in corrections:
        name = f"episode_fix_{p.parent.parent.name}_{p.parent.name}_{p.stem.split('_')[-1]}.h5"
        (folder / name).hardlink_to(p)
    return folder


def _weight(row: dict) -> str:
    if row["round"] == 0:
        return "-"
    w = dict(map(tuple, row.get("episode_weights", []))).get("episode_fix_*", 1.0)
    return f"{w:g}"


def _fit(row: dict, name: str) -> str:
    f = row.get(f"open_loop_{name}")
    return "-" if f is None else f"{f['right_wrist_cm']:.2f} ({f['hold_right_wrist_cm']:.2f})"


def _write(args, rows: list[dict], machine: dict, ec, doc_path: Path) -> None:
    cmd = "python -m benchmarks.bench_dagger " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    doc_path.parent.mkdir(parents=True, exist_ok=True)
    doc_path.write_text(json.dumps({"command": cmd, "machine": machine, "eval": ec.__dict__, "rounds": rows},
                                   indent=2, default=str))  # fmt: skip
    stages = list(rows[0]["summary"]["stage_rates"]) if rows else []
    lines = [
        f"# DAgger rounds on `{args.task}` (simulation), {args.preset} policy",
        "",
        f"Machine: {machine['cpu']}, {machine['logical_cpus']} logical CPUs, no GPU; "
        f"torch {machine.get('torch')}.",
        f"Command: `{cmd}`",
        f"Each round: {'/'.join(map(str, args.takeovers))} corrections recorded by `lima takeover` with "
        "the previous round's "
        f"policy driving for U({args.policy_seconds[0]:g}, {args.policy_seconds[1]:g}) s"
        + (f" or until the expert's cue held {args.cue_seconds:g} s" if args.cue_seconds is not None else "")
        + " (the expert with "
        "human-like disturbances after it; those it finished with success kept), then a new policy trained "
        f"from scratch for {args.budget_minutes:g} min on the {rows[0]['demos'] if rows else '?'} "
        f"demonstrations of `{args.demos}` plus every kept correction. Round 0: `{args.start_policy}`.",
        f"Evaluation: {ec.trials} trials on seeds {ec.seed}..{ec.seed + ec.trials - 1} every round, "
        f"{ec.max_seconds:g} s limit, "
        + (
            f"a chunk every step, temporally ensembled (m = {ec.ensemble:g})."
            if ec.ensemble is not None
            else f"{ec.execute_steps} actions executed per chunk."
        ),
        "",
        "| Round | corrections (kept / recorded) | SR | PSR | "
        + " | ".join(f"P{i + 1} {s}" for i, s in enumerate(stages))
        + " | train steps | fit train (cm) | fit held-out (cm) | closest offset (cm) | correction weight |",
        "|---|---|---|---|" + "---|" * len(stages) + "---|---|---|---|---|",
    ]
    for row in rows:
        s = row["summary"]
        new = f" (+{row['kept']} / {row['recorded']})" if "kept" in row else ""
        off = s.get("measures_mean", {}).get("cup_offset_m_min")
        lines.append(
            f"| {row['round']} | {row['corrections']}{new} | {100 * s['SR']:.0f}% | {100 * s['PSR']:.1f}% | "
            + " | ".join(f"{100 * v:.0f}%" for v in s["stage_rates"].values())
            + f" | {row['train_steps']} | {_fit(row, 'train')} | {_fit(row, 'heldout')} | "
            + ("-" if off is None else f"{100 * off:.1f}")
            + f" | {_weight(row)} |"
        )
    lines += [
        "",
        "Fit: open loop (`lima check`), the right wrist's mean distance between the chunk and the recorded "
        f"one over {args.open_loop_samples} sampled frames of the round's training folder (its labelled "
        "frames) and of the held-out episodes; holding still in brackets. Closest offset: the trials' mean "
        "closest horizontal offset between the cups' axes (Stack Cup's P2 needs 1.5 cm). Correction weight: "
        "how much more often a correction's window is drawn than a demonstration's (read from the run).",
    ]
    args.results.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
