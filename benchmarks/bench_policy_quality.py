"""Policy quality in simulation: LiMA ``tiny`` against its ablations and a LeRobot baseline, one harness.

    .venv/bin/lima-teleop record --rig sim --task stack_cup --operator scripted --episodes 100 \\
        --seed 1000 --out runs/bench_pq/episodes --image-size 128 --auto
    .venv/bin/python -m benchmarks.bench_policy_quality --data runs/bench_pq/demos --out runs/bench_pq \\
        --train-steps 500 --trials 20

Same data for every method (the recorded demonstrations, seeds 1000+, disjoint from the evaluation
seeds 0..trials-1), same training budget (the same number of optimizer steps at the same batch size, so
every method sees the same samples; a step budget, not a wall-clock one, because on a shared 2-core
machine the wall clock measures the neighbours as much as the method), same evaluation
(``workflows.evaluate``: same seeds, time limit, chunk execution). ACT is LeRobot's, trained by LeRobot's
trainer, sized down like LiMA tiny (ACT_OPTIONS) so that it trains in the same hours on a CPU. The
scripted expert, evaluated on the same seeds, is the reference the data came from.
Results: ``benchmarks/results/policy_quality.md`` / ``.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

TIMING = "bench_train_minutes.json"  # beside each trained run, so that --reuse still reports its minutes

# LeRobot ACT at a size comparable to LiMA tiny (defaults: dim_model 512, 8 heads, feed-forward 3200,
# 4 encoder layers, 4 VAE encoder layers); the ResNet-18 backbone and everything else stay LeRobot's.
ACT_OPTIONS = (
    "--policy.dim_model=256", "--policy.n_heads=4", "--policy.dim_feedforward=1024",
    "--policy.n_encoder_layers=2", "--policy.n_vae_encoder_layers=2",
)  # fmt: skip
VARIANTS = {
    "lima": {},  # the full method
    "lima_gaussian_prior": {"refiner_prior": "gaussian_crossattn"},  # w/o the latent Schroedinger bridge
    "lima_no_visual_intent": {"future_visual_intent": False},  # w/o the Dreamer's imagined views
    # the tiny preset before issue 22: tiled absolute chunks, latent MSE with the imagined views at full
    # weight, uniform bridge time, no augmentation, batch 8, the larger Dreamer
    "lima_issue6": {"relative_actions": False, "action_layout": "tile", "pad_mask": False,
                    "future_loss_weight": 1.0, "bridge_time_power": 1.0, "latent_shift": 0, "train_batch": 8,
                    "dreamer_width": 192, "dreamer_depth": 4},
    # the Refiner as a convolution + MLP over the chunk (lima/modeling_chunk_refiner.py), the Dreamer at
    # patch 8 (32 tokens) learning on 16 of each batch of 64: 119 samples/s against 41 for "lima" on Stack
    # Cup (this 2-core CPU; benchmarks/results/lima_refiner_stack_cup.md)
    "lima_chunk_mlp": {"refiner_arch": "chunk_mlp", "patch": 8, "dreamer_batch": 16, "train_batch": 64},
    # and the measured joint velocities into the Refiner (LimaConfig.velocity_input)
    "lima_chunk_mlp_vel": {"refiner_arch": "chunk_mlp", "patch": 8, "dreamer_batch": 16, "train_batch": 64,
                           "velocity_input": True},
    # and a read-out of the objects and their offsets to the right wrist from the Refiner's view features,
    # fed to its MLP (LimaConfig.object_aux; lima/object_targets.py says why)
    "lima_chunk_mlp_objects": {"refiner_arch": "chunk_mlp", "patch": 8, "dreamer_batch": 16,
                               "train_batch": 64, "velocity_input": True, "object_aux": 1.0,
                               "object_offsets": True},
}  # fmt: skip
# and without the random shift of the views: a shifted view moves the objects 8 px against the read-out's
# targets and the proprioception (the regression head stacked 7/40 without it, 1/40 with)
VARIANTS["lima_chunk_mlp_objects_noshift"] = {**VARIANTS["lima_chunk_mlp_objects"], "latent_shift": 0}
# and the Refiner's MLP taught on the recorded positions with 3 mm of noise (LimaConfig.object_teacher)
VARIANTS["lima_chunk_mlp_objects_teacher"] = {**VARIANTS["lima_chunk_mlp_objects"], "object_teacher": 0.003}
# the regression head (the floor LiMA must beat), as preset, with the joint velocities as an input, and
# with the views reaching its MLP only through that read-out of the objects and their wrist offsets
REGRESSION_VARIANTS = {
    "regression": {},
    "regression_vel": {"velocity_input": True},
    "regression_objects": {"velocity_input": True, "object_aux": 1.0, "objects_only": True,
                           "object_offsets": True},
}  # fmt: skip
# and its MLP trained on the recorded positions with 3 mm of noise in place of the read-out (teacher
# forcing, RegressionConfig.object_teacher), the read-out trained by its own loss alone
REGRESSION_VARIANTS["regression_objects_teacher"] = {**REGRESSION_VARIANTS["regression_objects"],
                                                     "object_teacher": 0.003}  # fmt: skip


def _args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="recorded demonstrations")
    ap.add_argument("--out", type=Path, required=True, help="runs and evaluation reports")
    ap.add_argument("--task", default="stack_cup", choices=sorted(_MEASURES))
    ap.add_argument(
        "--max-seconds", type=float, default=None,
        help="simulated time limit per trial (default: the task's, about twice its expert's duration)",
    )  # fmt: skip
    ap.add_argument("--train-steps", type=int, default=500, help="optimizer steps for every method")
    ap.add_argument("--batch-size", type=int, default=None, help="samples a step (default: each preset's)")
    ap.add_argument(
        "--budget-minutes", type=float, default=None,
        help="wall-clock training budget per learned method (then --train-steps is only an upper bound)",
    )  # fmt: skip
    ap.add_argument(
        "--schedule", default="paper", choices=["paper", "budget"],
        help="LiMA's and the regression head's lr schedule; 'budget' anneals over --budget-minutes",
    )  # fmt: skip
    ap.add_argument("--heldout", type=Path, default=None, help="episodes never trained on: open-loop fit")
    ap.add_argument("--eval-seed", type=int, default=0, help="trial i on seed S + i")
    ap.add_argument("--open-loop-samples", type=int, default=64)
    ap.add_argument("--lr", type=float, default=None, help="LiMA's peak lr (default: the preset's)")
    ap.add_argument("--tokenizer-steps", type=int, default=300, help="LiMA's tokenizer-only steps")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument(
        "--ensembles", type=float, nargs="*", default=[], metavar="M",
        help="also roll every method out temporally ensembled (a chunk every step, weights exp(-M i)), "
        "a row each ('METHOD ens M'), beside 8 actions per chunk",
    )  # fmt: skip
    ap.add_argument(
        "--no-plain", action="store_true",
        help="roll out only the --ensembles rows, not 8 actions per chunk",
    )  # fmt: skip
    ap.add_argument("--methods", default="scripted,lima,act,lima_gaussian_prior,lima_no_visual_intent")
    ap.add_argument(
        "--results", type=Path, default=None,
        help="results stem (default: benchmarks/results/policy_quality, with _TASK for tasks but Stack Cup)",
    )  # fmt: skip
    ap.add_argument("--reuse", action="store_true", help="keep runs and reports that already exist")
    ap.add_argument(
        "--tokenizer-from", type=Path, default=None, metavar="RUN",
        help="every LiMA variant adopts RUN's frozen tokenizer (default: the first variant pretrains one)",
    )  # fmt: skip
    return ap.parse_args()


def main() -> None:
    args = _args()
    if args.results is None:
        stem = "policy_quality" if args.task == "stack_cup" else f"policy_quality_{args.task}"
        args.results = Path("benchmarks/results") / stem
    max_seconds = args.max_seconds if args.max_seconds is not None else _MAX_SECONDS[args.task]

    from workflows.evaluate import EvalConfig, evaluate
    from workflows.machine import describe
    from workflows.open_loop import open_loop_check

    if args.no_plain and not args.ensembles:
        sys.exit("--no-plain leaves no rollout: name at least one --ensembles M")
    methods = args.methods.split(",")
    episodes = sorted(args.data.glob("episode_*.h5"))
    if not episodes:
        sys.exit(f"no episodes in {args.data}")
    ec = EvalConfig(
        task=args.task, trials=args.trials, seed=args.eval_seed, max_seconds=max_seconds, image_size=128,
        video_trials=2,
    )  # fmt: skip
    rows: dict[str, dict] = {}
    tokenizer_run: Path | None = args.tokenizer_from  # else the first LiMA variant's, adopted by the others
    for m in methods:
        run, report_dir = args.out / "runs" / m, args.out / "eval" / m
        if m in VARIANTS or m in REGRESSION_VARIANTS:
            make, steps, t_train = _lima_or_regression(args, m, run, tokenizer_run)
            tokenizer_run = tokenizer_run or run
        elif m == "act":
            make, steps, t_train = _act(args, run, episodes)
        elif m == "scripted":
            make, steps, t_train = _scripted(args.task)
        else:
            sys.exit(f"unknown method {m!r}")
        # the training's minutes and open-loop fit are kept beside the run before any rollout, so that a
        # benchmark stopped during its rollouts still reports them when rerun with --reuse
        timing = run / TIMING
        if t_train:
            timing.parent.mkdir(parents=True, exist_ok=True)
            timing.write_text(json.dumps({"train_minutes": t_train / 60}))
        minutes = json.loads(timing.read_text())["train_minutes"] if timing.is_file() else None
        figures = {}
        if m in VARIANTS or m in REGRESSION_VARIANTS:
            path = run / "bench_learning.json"
            if not (args.reuse and path.is_file()):
                path.write_text(json.dumps(_learning_figures(run, args, open_loop_check)))
            figures = json.loads(path.read_text())
        reps = {} if args.no_plain else {m: _evaluated(args, make, report_dir, ec, evaluate)}
        for e in args.ensembles:  # the same run, a chunk every step, ensembled
            ens = dataclasses.replace(ec, execute_steps=1, ensemble=e)
            reps[f"{m} ens {e:g}"] = _evaluated(
                args, make, report_dir.with_name(f"{m}_ens{e:g}"), ens, evaluate
            )
        for name, rep in reps.items():
            rows[name] = {"summary": rep["summary"], "policy": rep["policy"], "train_steps": steps,
                          "train_minutes": minutes} | figures  # fmt: skip
            print(
                f"[bench] {name}: SR {rep['summary']['SR']:.2f} PSR {rep['summary']['PSR']:.2f}", flush=True
            )
        _write(args, rows, describe(), len(episodes), ec)


def _evaluated(args, make, report_dir: Path, ec, evaluate) -> dict:
    """The report of ``make``'s policy under ``ec`` (reused with ``--reuse`` when it exists)."""
    if args.reuse and (report_dir / "report.json").is_file():
        return json.loads((report_dir / "report.json").read_text())
    return evaluate(make, report_dir, ec).to_json()


def _train_config(args, tokenizer_run: Path | None):
    from lima.trainer import TrainConfig

    n = args.train_steps
    return TrainConfig(
        steps=n, batch_size=args.batch_size, warmup_steps=min(100, n),
        decay_steps=n if args.budget_minutes is None else 10 * n, checkpoint_every=n, peak_lr=args.lr,
        tokenizer_steps=args.tokenizer_steps, tokenizer_batch=16, max_minutes=args.budget_minutes,
        schedule=args.schedule, tokenizer_from=None if tokenizer_run is None else str(tokenizer_run),
    )  # fmt: skip


def _lima_or_regression(args, m: str, run: Path, tokenizer_run: Path | None):
    """A LiMA variant or the regression head, trained unless reused: (its policy maker, steps, training s)."""
    from lima.configuration_lima import preset
    from lima.configuration_regression import RegressionConfig
    from lima.trainer import train
    from workflows.eval_policies import LimaEvalPolicy, RegressionEvalPolicy

    t_train = 0.0
    if not (args.reuse and (run / "history.json").is_file()):
        t0 = time.perf_counter()
        if m in REGRESSION_VARIANTS:
            cfg = RegressionConfig(**REGRESSION_VARIANTS[m])
        else:
            cfg = preset("tiny", **VARIANTS[m])
        train(args.data, run, cfg, _train_config(args, tokenizer_run))
        t_train = time.perf_counter() - t0
    steps = int(json.loads((run / "history.json").read_text())[-1]["step"])
    if m in REGRESSION_VARIANTS:
        return (lambda rig, _run=run: RegressionEvalPolicy(_run)), steps, t_train
    return (lambda rig, _run=run: LimaEvalPolicy(_run)), steps, t_train


def _act(args, run: Path, episodes: list[Path]):
    """LeRobot's ACT on the exported episodes, trained unless reused: (its policy maker, steps,
    training s)."""
    from workflows.lerobot_baseline import LeRobotEvalPolicy, train_lerobot_policy

    t_train = 0.0
    model_dir = run / "pretrained_model_path.txt"
    if not (args.reuse and model_dir.is_file()):
        from recorder.lerobot_export import export_lerobot

        ds = args.out / "lerobot_dataset"
        if not ds.is_dir():
            export_lerobot(episodes, ds, repo_id="lima/bench_pq")
        t0 = time.perf_counter()
        budget = {} if args.budget_minutes is None else {"max_minutes": args.budget_minutes, "save_freq": 50}
        trained = train_lerobot_policy(
            ds, run, "act", steps=args.train_steps, batch_size=args.batch_size or 8, num_workers=2,
            extra_args=ACT_OPTIONS, **budget,
        )  # fmt: skip
        model_dir.write_text(str(trained))
        t_train = time.perf_counter() - t0
    trained_path = Path(model_dir.read_text())
    steps = int(json.loads((run / "baseline.json").read_text())["steps"])
    return (lambda rig, _p=trained_path: LeRobotEvalPolicy(_p)), steps, t_train


def _scripted(task: str):
    from workflows.eval_policies import ScriptedEvalPolicy

    return (lambda rig: ScriptedEvalPolicy(rig, task)), 0, 0.0


# Per task, the measures reported per method (each trial's extreme, averaged over the trials): the
# summary key, the column header, the scale to the header's unit; then what they mean, for the notes.
_MEASURES: dict[str, tuple[tuple[tuple[str, str, float], ...], str]] = {
    "stack_cup": (
        (("red_lift_m_max", "red cup highest (cm)", 100.0),
         ("cup_offset_m_min", "closest offset (cm)", 100.0)),
        "the red cup's lowest point's greatest height above the table, and the closest horizontal offset "
        "between the two cups' axes (P2 needs 1.5 cm)",
    ),
    "assemble_package": (
        (("black_lift_m_max", "black part highest (cm)", 100.0),
         ("clear_lift_m_max", "transparent part highest (cm)", 100.0),
         ("part_offset_m_min", "closest offset (cm)", 100.0)),
        "each part's lowest point's greatest height above the table (P1 and P2 need it 2 cm up, held), "
        "and the closest horizontal offset between the two parts' axes (P3 needs 0.8 cm)",
    ),
    "make_coffee": (
        (("bag_tilt_deg_max", "bag most tilted (deg)", 1.0),
         ("kettle_tilt_deg_max", "kettle most tilted (deg)", 1.0),
         ("cup_zone_m_min", "cup nearest the zone (cm)", 100.0)),
        "each container's greatest tilt from upright (a pour needs 75 deg, held over the cup for 1 s), "
        "and how near the cup's bottom came to the hand-over zone (P3 needs 0)",
    ),
}  # fmt: skip
# Per task, the evaluation's simulated time limit: about twice the scripted expert's duration (Stack Cup
# 11 s, Assemble Package 16 s, Make Coffee 20 s on seed 0), so a slower policy is not cut off.
_MAX_SECONDS = {"stack_cup": 25.0, "assemble_package": 35.0, "make_coffee": 45.0}


def _learning_figures(run: Path, args, open_loop_check) -> dict:
    """Training throughput (samples/s over the run's logged intervals) and the open-loop fit of the run's
    chunks on training frames and, with --heldout, on episodes never trained on (the right wrist's mean
    distance from the recorded chunk's, cm, beside holding still)."""
    hist = json.loads((run / "history.json").read_text())
    rates = [h["samples_per_s"] for h in hist[1:] if "samples_per_s" in h]
    rates = rates or [hist[-1].get("samples_per_s", 0.0)]
    out: dict = {"samples_per_s": float(sum(rates) / len(rates)), "batch": None}
    state = json.loads((run / "checkpoints" / "last" / "config.json").read_text())
    out["batch"] = args.batch_size or state.get("train_batch")
    for name, data in (("train", args.data), ("heldout", args.heldout)):
        if data is None:
            continue
        rep = open_loop_check(run, data, samples=args.open_loop_samples, seed=0)
        aged = rep.aged.get(16, {}).get("right_wrist_cm")  # LiMA: the intent of 16 steps before
        out[f"open_loop_{name}"] = {"right_wrist_cm": rep.wrist_error_cm["right"],
                                    "hold_right_wrist_cm": rep.wrist_hold_cm["right"],
                                    "right_arm_rad": rep.policy_error["right_arm"],
                                    "right_hand_rad": rep.policy_error["right_hand"],
                                    "right_wrist_cm_intent16": aged}  # fmt: skip
    return out


def _fit(r: dict, name: str) -> str:
    f = r.get(f"open_loop_{name}")
    if f is None:
        return "-"
    aged = f.get("right_wrist_cm_intent16")
    return (
        f"{f['right_wrist_cm']:.2f}"
        + (f" / {aged:.2f}" if aged is not None else "")
        + (f" ({f['hold_right_wrist_cm']:.2f})")
    )


def _measure(summary: dict, key: str, scale: float) -> str:
    v = summary.get("measures_mean", {}).get(key)
    return "-" if v is None else f"{scale * v:.1f}"


def _tokenizer_line(source: Path | None) -> str:
    shared = (
        "with its encoded views (`TrainConfig.tokenizer_from`), as the paper's variants share one frozen VAE."
    )
    if source is not None:
        return (
            f"Every LiMA variant adopts the frozen tokenizer of `{source}` {shared} "
            "No minutes include pretraining it."
        )
    return (
        "The LiMA variants share one visual tokenizer: the first one trained pretrains it (its minutes "
        f"include that and encoding the views), the others adopt it frozen {shared}"
    )


def _seed(path: Path) -> int:
    import h5py

    with h5py.File(path, "r") as f:
        return int(f.attrs["seed"])


def _write(args, rows: dict, machine: dict, n_episodes: int, ec) -> None:
    from lima.configuration_lima import preset

    seeds = sorted(_seed(p) for p in args.data.glob("episode_*.h5"))
    args.results.parent.mkdir(parents=True, exist_ok=True)
    lima_lr = args.lr if args.lr is not None else preset("tiny").optimizer_lr
    cmd = "python -m benchmarks.bench_policy_quality " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    doc = {
        "command": cmd,
        "lima_peak_lr": lima_lr,
        "machine": machine,
        "episodes": n_episodes,
        "eval": ec.__dict__,
        "methods": rows,
    }
    args.results.with_suffix(".json").write_text(json.dumps(doc, indent=2, default=str))
    stages = next(iter(rows.values()))["summary"]["stage_rates"].keys() if rows else []
    measures, measures_text = _MEASURES[args.task]
    lines = [
        f"# Policy quality on `{args.task}` (simulation)",
        "",
        f"Machine: {machine['cpu']}, {machine['logical_cpus']} logical CPUs, no GPU; "
        f"torch {machine.get('torch')}.",
        f"Data: {n_episodes} demonstrations by the scripted expert, seeds {seeds[0]}..{seeds[-1]} (read from "
        f"the files), recorded with `lima-teleop record --rig sim --task {args.task} --operator scripted "
        "--episodes N --seed S --image-size 128 --auto` (in parallel runs over consecutive seed ranges).",
        f"Evaluation: {ec.trials} trials per method on seeds {ec.seed}..{ec.seed + ec.trials - 1}, "
        f"{ec.max_seconds:.0f} s limit, {ec.execute_steps} actions executed per chunk (rows 'ens M': the "
        "same run asked every step, its running chunks temporally ensembled with weights exp(-M i), "
        "oldest first).",
        f"Command: `{cmd}`",
        f"Training: {args.batch_size or 'each preset' + chr(39) + 's'} samples a step; "
        + (
            f"a wall-clock budget of {args.budget_minutes:g} min per method (steps are what fit in it), "
            if args.budget_minutes
            else ""
        )
        + f"LiMA at a peak learning rate of {lima_lr:g} "
        f"({'--lr' if args.lr is not None else 'the tiny preset'}), 100 warm-up steps, "
        + (
            "then a cosine to 0.06x over the wall-clock budget"
            if args.schedule == "budget"
            else "linear decay over the run"
        )
        + "; ACT with LeRobot's own optimizer settings.",
        "",
        "| Method | SR | PSR | "
        + " | ".join(f"P{i + 1} {s}" for i, s in enumerate(stages))
        + " | Time (ms) | train steps | train min | samples/s | fit train (cm) | fit held-out (cm) | "
        + " | ".join(h for _, h, _ in measures)
        + " |",
        "|---|---|---|" + "---|" * len(stages) + "---|---|---|---|---|---|" + "---|" * len(measures),
    ]
    for m, r in rows.items():
        s = r["summary"]
        tmin = f"{r['train_minutes']:.1f}" if r["train_minutes"] else "-"
        rate = f"{r['samples_per_s']:.0f}" if r.get("samples_per_s") else "-"
        lines.append(
            f"| {m} | {100 * s['SR']:.0f}% | {100 * s['PSR']:.1f}% | "
            + " | ".join(f"{100 * v:.0f}%" for v in s["stage_rates"].values())
            + f" | {s['inference_time_ms']:.1f} | {r['train_steps'] or '-'} | {tmin} | {rate} | "
            + f"{_fit(r, 'train')} | {_fit(r, 'heldout')} | "
            + " | ".join(_measure(s, key, scale) for key, _, scale in measures)
            + " |"
        )
    lines += [
        "",
        "Time: LiMA's amortized inference time per Refiner update, (T_D + dT T_R) / dT, on this CPU; the "
        "regression head's and the LeRobot policy's mean time per chunk; the scripted expert's retarget "
        "time per step.",
        "Fit: open loop (`lima check`), the right wrist's mean distance between the run's chunk and the "
        f"recorded one over {args.open_loop_samples} sampled frames of the training episodes and of "
        f"held-out episodes ({args.heldout or 'none given'}); for LiMA also with the intent computed 16 "
        "steps before the frame (after the slash), as the asynchronous runtime hands it over; holding "
        "still in brackets.",
        f"How close the trials came (means over the trials): {measures_text}.",
        _tokenizer_line(args.tokenizer_from),
    ]
    args.results.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
