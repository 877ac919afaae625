"""What limits the regression head at placing: how many actions of each chunk run open loop, and
whether the learning rate anneals within the wall-clock budget.

    python -m benchmarks.bench_chunk_execution --data runs/sc/train --heldout runs/sc/heldout \\
        --tokenizer-from runs/sc/tok --out runs/sc/exec --budget-minutes 14 --schedules paper budget \\
        --execute-steps 8 4 2 --trials 20 --eval-seed 20000

The policy-quality table has the regression head grasping the cup in 90% of trials and stacking it in
none: it carries the cup over the blue one and lets go 3-6 cm off. Two cheap suspects, measured here
side by side on the same demonstrations, the same frozen tokenizer and the same trial seeds:

- ``--execute-steps``: the evaluator runs the first E actions of each 32-step chunk before asking
  again (8 in every earlier table). Fewer means more feedback from the cup's position while placing.
  It changes nothing in training: each run is evaluated at every E. ``ensM``: the head is asked every
  step and the running chunks are temporally ensembled (ACT's scheme, ``workflows.temporal_ensemble``).
- ``--schedules``: "paper" is the trainer's step schedule, which at a fixed budget of unknown step
  count stays near the peak learning rate (the bench sets decay over 10x the step cap); "budget" anneals
  with a cosine to 0.06x over the wall clock (``TrainConfig.schedule``).

- ``--runs SCHEDULE:SHIFT``: also the random-shift augmentation of the cached latents (grid cells;
  -1: the preset's), which moves each camera's view against the proprioception.

Each run trains for the same minutes of optimizer steps (encoding is not in them), is measured open
loop (``lima check``: training frames and held-out episodes) and then closed loop. Results:
``benchmarks/results/chunk_execution_<task>.md`` / ``.json`` (``--results``); with ``--keep-rows``
the file's rows that this command does not remake stay, each row naming the command that made it.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="demonstrations")
    ap.add_argument("--heldout", type=Path, default=None, help="episodes never trained on: open-loop fit")
    ap.add_argument("--tokenizer-from", type=Path, required=True, metavar="RUN", help="frozen tokenizer")
    ap.add_argument("--out", type=Path, required=True, help="runs and evaluation reports")
    ap.add_argument("--task", default="stack_cup")
    ap.add_argument("--preset", default="regression")
    ap.add_argument("--schedules", nargs="+", default=["paper", "budget"], choices=["paper", "budget"])
    ap.add_argument(
        "--execute-steps", nargs="+", default=["8", "4", "2"], metavar="E",
        help="each run's rollouts: E actions per chunk, or ensM (a chunk every step, temporally ensembled "
        "with weights exp(-M i): workflows.temporal_ensemble)",
    )  # fmt: skip
    ap.add_argument(
        "--latent-shifts", type=int, nargs="+", default=[-1],
        help="random-shift augmentation of the latents, grid cells, for each run (-1: the preset's)",
    )  # fmt: skip
    ap.add_argument(
        "--runs", nargs="+", default=None, metavar="SCHEDULE:SHIFT[:OBJECT_AUX[:FLAGS]]",
        help="the runs to make, e.g. paper:-1 budget:-1 budget:0:1 (instead of every schedule x shift); "
        "the optional third field is the weight of the head's object read-out (object_aux), the fourth "
        "'+'-joined flags: 'nostate' for a head without the proprioceptive input, 'keypoints' for "
        "spatial soft-argmax view features (view_features='keypoints', conv_width 32), 'objectsonly' for "
        "views that reach the MLP only through the object read-out (objects_only; needs OBJECT_AUX > 0), "
        "'offsets' for a read-out that also places the objects relative to the right wrist (object_offsets), "
        "'absolute' for chunks of absolute joint targets (relative_actions off), 'flow' for a head that "
        "samples its chunk by flow matching (objective='flow_matching') instead of regressing it with L1, "
        "'vel' for a head that also takes the measured joint velocities (velocity_input), 'veldrop' for "
        "one that hides them from half the training samples (velocity_dropout=0.5)",
    )  # fmt: skip
    ap.add_argument("--budget-minutes", type=float, default=14.0, help="optimizer-step minutes per run")
    ap.add_argument("--max-steps", type=int, default=100_000, help="upper bound on optimizer steps")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--eval-seed", type=int, default=20000, help="trial i on seed S + i")
    ap.add_argument("--max-seconds", type=float, default=25.0)
    ap.add_argument("--open-loop-samples", type=int, default=64)
    ap.add_argument("--results", type=Path, default=None, help="results stem")
    ap.add_argument(
        "--title", default="Chunk execution and learning-rate annealing",
        help="the results file's heading (before ', <preset> head on <task>')",
    )  # fmt: skip
    ap.add_argument("--reuse", action="store_true", help="keep runs and reports that already exist")
    ap.add_argument(
        "--keep-rows", action="store_true",
        help="keep the results file's rows that this command does not remake (each row names its command)",
    )  # fmt: skip
    args = ap.parse_args()
    from robots.errors import ConfigError
    from workflows.chunk_execution import parse_execution

    try:
        args.execute_steps = [parse_execution(e) for e in args.execute_steps]
    except ConfigError as err:
        ap.error(f"--execute-steps: {err}")
    if args.results is None:
        args.results = Path("benchmarks/results") / f"chunk_execution_{args.task}"

    from workflows.machine import describe

    cmd = "python -m benchmarks.bench_chunk_execution " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    kept = _kept_rows(args) if args.keep_rows else []
    rows: list[dict] = []
    combos = [(sc, sh, 0.0, frozenset()) for sh in args.latent_shifts for sc in args.schedules]
    if args.runs:
        combos = [_run_spec(r) for r in args.runs]
    for schedule, shift, aux, flags in combos:
        name, base = _trained_run(args, schedule, shift, aux, flags)
        for e, m in args.execute_steps:
            summary = _evaluated(args, name, Path(base["run"]), e, m)
            rows.append(base | {"execute_steps": e, "ensemble": m, "eval_seed": args.eval_seed,
                                "summary": summary, "command": cmd})  # fmt: skip
            print(
                f"[exec] {name} E={_e(rows[-1])}: SR {summary['SR']:.2f} PSR {summary['PSR']:.2f}", flush=True
            )
            remade = {_key(r) for r in rows}
            _write(args, [r for r in kept if _key(r) not in remade] + rows, describe())


def _trained_run(
    args, schedule: str, shift: int, aux: float, flags: frozenset = frozenset()
) -> tuple[str, dict]:
    """The run of one (schedule, latent shift, object read-out) point, trained unless ``--reuse`` finds
    it, with its training facts and open-loop fit: (its name, its row's common fields)."""
    from lima.trainer import TrainConfig, resolve_preset, train
    from workflows.open_loop import open_loop_check

    preset = resolve_preset(args.preset)
    if shift >= 0:
        preset = preset.replace(latent_shift=shift)
    if aux:
        preset = preset.replace(object_aux=aux)
    if "nostate" in flags:
        preset = preset.replace(state_input=False)
    name = (schedule if shift < 0 else f"{schedule}_shift{shift}") + (f"_objects{aux:g}" if aux else "")
    if "keypoints" in flags:
        preset = preset.replace(view_features="keypoints", conv_width=32)
    if "objectsonly" in flags:
        preset = preset.replace(objects_only=True)
    if "offsets" in flags:
        preset = preset.replace(object_offsets=True)
    if "absolute" in flags:
        preset = preset.replace(relative_actions=False)
    if "flow" in flags:
        preset = preset.replace(objective="flow_matching")
    if "vel" in flags or "veldrop" in flags:
        preset = preset.replace(velocity_input=True)
    if "veldrop" in flags:
        preset = preset.replace(velocity_dropout=0.5)
    name += "".join(f"_{f}" for f in sorted(flags))
    run = args.out / "runs" / name
    timing = run / "bench_train_minutes.json"
    if not (args.reuse and (run / "history.json").is_file()):
        tc = TrainConfig(
            steps=args.max_steps, warmup_steps=100, decay_steps=10 * args.max_steps,
            checkpoint_every=args.max_steps, max_minutes=args.budget_minutes, schedule=schedule,
            budget_includes_setup=False, tokenizer_from=str(args.tokenizer_from),
        )  # fmt: skip
        t0 = time.perf_counter()
        train(args.data, run, preset, tc, progress=False)
        timing.write_text(json.dumps({"train_minutes": (time.perf_counter() - t0) / 60}))
    hist = json.loads((run / "history.json").read_text())
    base = {"schedule": schedule, "latent_shift": preset.latent_shift, "run": str(run),
            "data": str(args.data),
            "object_aux": getattr(preset, "object_aux", 0.0),
            "state_input": getattr(preset, "state_input", True),
            "velocity_input": getattr(preset, "velocity_input", False),
            "velocity_dropout": getattr(preset, "velocity_dropout", 0.0),
            "relative_actions": preset.relative_actions,
            "objective": getattr(preset, "objective", "l1"),
            "view_features": getattr(preset, "view_features", "flatten")
            + ("+objects only" if getattr(preset, "objects_only", False) else "")
            + ("+wrist offsets" if getattr(preset, "object_offsets", False) else ""),
            "train_steps": int(hist[-1]["step"]),
            "final_lr": hist[-1].get("lr"), "final_loss": hist[-1].get("loss")}  # fmt: skip
    rates = [h["samples_per_s"] for h in hist[1:] if "samples_per_s" in h]
    base["samples_per_s"] = sum(rates) / len(rates) if rates else None
    if timing.is_file():
        base["train_minutes"] = json.loads(timing.read_text())["train_minutes"]
    for split, folder in (("train", args.data), ("heldout", args.heldout)):
        if folder is not None:
            rep = open_loop_check(run, folder, samples=args.open_loop_samples, seed=0)
            base[f"open_loop_{split}"] = {"right_wrist_cm": rep.wrist_error_cm["right"],
                                         "hold_right_wrist_cm": rep.wrist_hold_cm["right"]}  # fmt: skip
    return name, base


def _e(row: dict) -> str:
    """A row's execution: E, or "ens M" for a temporal ensemble."""
    m = row.get("ensemble")
    return str(row["execute_steps"]) if m is None else f"ens {m:g}"


def _evaluated(args, name: str, run: Path, execute_steps: int, ensemble: float | None = None) -> dict:
    """The closed-loop summary of ``run`` executing ``execute_steps`` actions per chunk, or with
    ``ensemble`` a temporally ensembled chunk every step (reused with ``--reuse`` when its report
    exists)."""
    from workflows.eval_policies import choose_policy
    from workflows.evaluate import EvalConfig, evaluate

    ec = EvalConfig(task=args.task, trials=args.trials, seed=args.eval_seed, max_seconds=args.max_seconds,
                    execute_steps=execute_steps, ensemble=ensemble, image_size=128,
                    video_trials=1)  # fmt: skip
    how = f"e{execute_steps}" if ensemble is None else f"ens{ensemble:g}"
    report_dir = args.out / "eval" / f"{name}_{how}_s{args.eval_seed}"
    if args.reuse and (report_dir / "report.json").is_file():
        return json.loads((report_dir / "report.json").read_text())["summary"]
    return evaluate(choose_policy(str(run), args.task).make, report_dir, ec).to_json()["summary"]


def _run_spec(text: str) -> tuple[str, int, float, frozenset]:
    """``SCHEDULE:SHIFT[:OBJECT_AUX[:FLAGS]]`` as (schedule, shift, object_aux, flags)."""
    parts = text.split(":")
    flags = frozenset(parts[3].split("+")) if len(parts) == 4 else frozenset()
    ok = 2 <= len(parts) <= 4 and parts[0] in ("paper", "budget") and flags <= FLAGS
    if not ok:
        raise SystemExit(
            f"--runs {text!r}: expected SCHEDULE:SHIFT[:OBJECT_AUX[:FLAGS]], SCHEDULE paper or budget, "
            f"FLAGS some of {sorted(FLAGS)} joined by '+'"
        )
    return parts[0], int(parts[1]), float(parts[2]) if len(parts) >= 3 else 0.0, flags


FLAGS = frozenset({"nostate", "keypoints", "objectsonly", "offsets", "absolute", "flow", "vel", "veldrop"})


def _key(row: dict) -> tuple:
    return (row.get("data", "runs/sc/train"), row["schedule"], row.get("latent_shift"),
            row.get("object_aux", 0.0), row.get("state_input", True), row.get("view_features", "flatten"),
            row.get("relative_actions", True), row.get("objective", "l1"), row["execute_steps"],
            row.get("eval_seed", 20000), row.get("velocity_input", False),
            row.get("velocity_dropout", 0.0), row.get("ensemble"))  # fmt: skip


def _kept_rows(args) -> list[dict]:
    """The rows of an earlier results file, each with the command that made it."""
    path = args.results.with_suffix(".json")
    if not path.is_file():
        return []
    doc = json.loads(path.read_text())
    words = doc["command"].split()
    seed = int(words[words.index("--eval-seed") + 1]) if "--eval-seed" in words else 20000
    return [{"command": doc["command"], "eval_seed": seed} | r for r in doc["rows"]]


def _state_input(row: dict) -> str:
    if not row.get("state_input", True):
        return "no"
    if not row.get("velocity_input", False):
        return "q"
    drop = row.get("velocity_dropout", 0.0)
    return f"q + qd (hidden from {100 * drop:.0f}%)" if drop else "q + qd"


def _fit(row: dict, name: str) -> str:
    f = row.get(f"open_loop_{name}")
    return "-" if f is None else f"{f['right_wrist_cm']:.2f} ({f['hold_right_wrist_cm']:.2f})"


def _write(args, rows: list[dict], machine: dict) -> None:
    commands = list(dict.fromkeys(r["command"] for r in rows))
    doc = {"command": commands[-1], "commands": commands, "machine": machine, "rows": rows}
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.with_suffix(".json").write_text(json.dumps(doc, indent=2, default=str))
    stages = list(rows[0]["summary"]["stage_rates"]) if rows else []
    folders = sorted({r.get("data", "runs/sc/train") for r in rows} | {str(args.data)})
    counts = ", ".join(f"{len(list(Path(f).glob('episode_*.h5')))} in `{f}`" for f in folders)
    lines = [
        f"# {args.title}, {args.preset} head on `{args.task}` (simulation)",
        "",
        f"Machine: {machine['cpu']}, {machine['logical_cpus']} logical CPUs, no GPU; "
        f"torch {machine.get('torch')}.",
        *(f"Command {i + 1}: `{c}`" for i, c in enumerate(commands)),
        f"Data (each row's folder): {counts} demonstrations; the frozen tokenizer of "
        f"`{args.tokenizer_from}`. Each run: {args.budget_minutes:g} min of optimizer steps. "
        f"Evaluation: {args.trials} trials per row, trial i on seed S + i, {args.max_seconds:g} s limit, "
        "E actions executed per chunk (ens M: a chunk every step, temporally ensembled with weights "
        "exp(-M i) from the oldest).",
        "",
        "| command | data | schedule | latent shift | object aux | state input | views | actions | objective "
        "| E "
        "| seeds S | SR | PSR | "
        + " | ".join(f"P{i + 1} {s}" for i, s in enumerate(stages))
        + " | train steps | final lr | fit train (cm) | fit held-out (cm) | closest offset (cm) | "
        "red cup highest (cm) |",
        "|" + "---|" * (13 + len(stages) + 6),
    ]
    for row in rows:
        s = row["summary"]
        m = s.get("measures_mean", {})
        off, lift = m.get("cup_offset_m_min"), m.get("red_lift_m_max")
        lr = row.get("final_lr")
        lines.append(
            f"| {commands.index(row['command']) + 1} | `{row.get('data', 'runs/sc/train')}` | "
            f"{row['schedule']} | {row.get('latent_shift', '-')} | "
            f"{row.get('object_aux', 0.0):g} | {_state_input(row)} | "
            f"{row.get('view_features', 'flatten')} | "
            f"{'relative' if row.get('relative_actions', True) else 'absolute'} | "
            f"{row.get('objective', 'l1')} | "
            f"{_e(row)} | {row.get('eval_seed', 20000)} | "
            f"{100 * s['SR']:.0f}% | {100 * s['PSR']:.1f}% | "
            + " | ".join(f"{100 * v:.0f}%" for v in s["stage_rates"].values())
            + f" | {row['train_steps']} | {'-' if lr is None else f'{lr:.1e}'} | {_fit(row, 'train')} | "
            + f"{_fit(row, 'heldout')} | {'-' if off is None else f'{100 * off:.1f}'} | "
            + f"{'-' if lift is None else f'{100 * lift:.1f}'} |"
        )
    lines += [
        "",
        "Fit: open loop (`lima check`), the right wrist's mean distance between the chunk and the recorded "
        f"one over {args.open_loop_samples} sampled frames of the training and the held-out episodes; "
        "holding still in brackets. Closest offset: the trials' mean closest horizontal offset between the "
        "cups' axes (P2 needs 1.5 cm); red cup highest: the mean greatest lift of its lowest point.",
    ]
    md = args.results.with_suffix(".md")
    notes = md.read_text().partition(NOTES)[2] if md.is_file() else ""
    md.write_text("\n".join(lines) + "\n" + (f"\n{NOTES}{notes}" if notes else ""))


# the results file's hand-written reading, which regenerating the table keeps
NOTES = "## What it says"


if __name__ == "__main__":
    main()
