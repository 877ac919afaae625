"""``lima``: train, eval, demo and dashboard. Thin wiring over the library APIs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from robots.errors import ConfigError
from workflows.cli_errors import run_command

# the presets of teleop.experts.Disturbances.named (not imported here: it loads every expert)
DISTURBANCES = "none, human or human-loose"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lima", description="LiMA: train, evaluate and demo the policy on the rig."
    )
    sub = p.add_subparsers(dest="command", required=True)
    _add_demo(sub)
    _add_train(sub)
    _add_eval(sub)
    _add_takeover(sub)
    _add_check(sub)
    _add_export(sub)
    _add_baseline_train(sub)
    _add_dashboard(sub)
    return p


def _add_demo(sub) -> None:
    d = sub.add_parser("demo", help="run the main job on the simulated rig and write a report")
    d.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    d.add_argument("--seed", type=int, default=0, help="seed of the demonstrations' and trials' scenes")
    d.add_argument("--episodes", type=int, default=None, help="demonstrations to record (default 12)")
    d.add_argument("--train-minutes", type=float, default=None, help="training budget (default 6)")
    d.add_argument("--trials", type=int, default=None, help="closed-loop evaluation trials (default 4)")
    d.add_argument("--quick", action="store_true", help="every stage at toy scale, well under a minute (CI)")
    d.add_argument("--dashboard", action="store_true", help="then show episodes and policy in the browser")
    d.add_argument("--host", default="127.0.0.1", help="dashboard address (default loopback only)")
    d.add_argument("--port", type=int, default=8080, help="dashboard port")


def _add_train(sub) -> None:
    t = sub.add_parser("train", help="train LiMA on recorded episodes")
    t.add_argument("--data", type=Path, required=True, help="folder of episode files")
    t.add_argument("--preset", choices=["tiny", "paper", "regression"], default="tiny",
                   help="LiMA tiny or paper, or the regression baseline on frozen latents")  # fmt: skip
    t.add_argument("--out", type=Path, required=True, help="run folder (checkpoints, logs, curves)")
    t.add_argument("--steps", type=int, default=2000)
    t.add_argument("--batch-size", type=int, default=None, help="samples a step (default: the preset's)")
    t.add_argument("--max-minutes", type=float, default=None,
                   help="wall-clock budget, tokenizer and encoding included")  # fmt: skip
    t.add_argument("--lr", type=float, default=None, help="peak learning rate (default: the preset's)")
    t.add_argument(
        "--schedule", choices=["paper", "budget"], default="paper",
        help="learning-rate schedule: the paper's over steps, or (with --max-minutes) a cosine to 0.06x "
        "over the wall-clock budget",
    )  # fmt: skip
    t.add_argument(
        "--warmup",
        type=int,
        default=None,
        help="warm-up steps (default: the paper's 2.5K, capped at 5%% of --steps)",
    )
    t.add_argument("--workers", type=int, default=2)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument(
        "--episode-weight", action="append", default=[], metavar="PATTERN=W",
        help="draw the windows of episode files matching PATTERN W times as often, e.g. "
        "'episode_fix_*=3' for a DAgger round's corrections (repeat; the first match counts)",
    )  # fmt: skip
    t.add_argument(
        "--tokenizer-steps", type=int, default=500,
        help="steps training the visual tokenizer alone before it is frozen and every view encoded once",
    )  # fmt: skip
    t.add_argument(
        "--joint-tokenizer", action="store_true", help="train the tokenizer with the policy instead"
    )
    t.add_argument(
        "--tokenizer-from", type=Path, default=None, metavar="RUN",
        help="adopt RUN's frozen tokenizer and its encoded views instead of pretraining one (ablations)",
    )  # fmt: skip
    t.add_argument("--resume", action="store_true")


def _add_eval(sub) -> None:
    e = sub.add_parser("eval", help="roll a policy out in closed loop on the simulated rig; SR, PSR, stages")
    e.add_argument(
        "--policy", required=True, help="RUN (a lima train folder) | scripted | replay:DIR | lerobot:RUN"
    )
    e.add_argument("--task", default="stack_cup", help="simulated task")
    e.add_argument("--trials", type=int, default=20)
    e.add_argument("--seed", type=int, default=0, help="trial i uses seed + i")
    e.add_argument("--out", type=Path, default=None, help="report folder (default runs/eval/<policy>-<task>)")
    e.add_argument("--max-seconds", type=float, default=25.0, help="simulated time limit per trial")
    e.add_argument("--execute-steps", type=int, default=None,
                   help="actions executed from each chunk (default 8; 1 with --ensemble)")  # fmt: skip
    e.add_argument("--ensemble", type=float, default=None, metavar="M",
                   help="ask the policy every step and send the temporal ensemble of its running chunks, "
                   "weighted exp(-M i) from the oldest (ACT's; M = 0.01 is theirs); on the real rig the "
                   "policy must then answer within a control period")  # fmt: skip
    e.add_argument("--image-size", type=int, default=None, help="camera px (default: the policy's)")
    e.add_argument("--video-trials", type=int, default=2, help="trials with a saved rollout video")
    e.add_argument("--disturbances", default="none", help=f"scripted policy only: {DISTURBANCES}")
    e.add_argument("--sampling-noise", type=float, default=None,
                   help="LiMA: bridge sampling noise scale, 0 = deterministic (default 1)")  # fmt: skip
    e.add_argument("--sync", action="store_true", help="LiMA: run the Dreamer on every Refiner call")
    e.add_argument("--rig", choices=["sim", "real"], default="sim", help="real: operator-judged trials")
    e.add_argument("--rig-file", type=Path, default=None, help="the lab's rig file (--rig real)")


def _add_takeover(sub) -> None:
    tk = sub.add_parser(
        "takeover", help="record corrections: a policy drives, then the scripted expert takes over (DAgger)"
    )
    tk.add_argument("--policy", required=True, help="RUN (a lima train folder) | lerobot:RUN")
    tk.add_argument("--task", default="stack_cup", help="simulated task (its expert must support takeover)")
    tk.add_argument("--episodes", type=int, default=10)
    tk.add_argument("--seed", type=int, default=5000, help="episode i uses seed + i (apart from the eval's)")
    tk.add_argument(
        "--out", type=Path, required=True, help="folder of episode files (like lima-teleop record)"
    )
    tk.add_argument("--policy-seconds", type=float, nargs=2, default=(3.0, 9.0), metavar=("LO", "HI"),
                    help="the policy drives for a uniform draw from [LO, HI] s, then the expert")  # fmt: skip
    tk.add_argument(
        "--cue-seconds", type=float, default=None, metavar="S",
        help="take over once the expert's cue has held S s, if before the drawn time (Stack Cup: the cup "
        "rests on the blue cup in the hand; S = 0.5 starts the corrections at the catch, before a policy "
        "stuck there knocks the cups over: benchmarks/results/takeover_cue_stack_cup.md)",
    )  # fmt: skip
    tk.add_argument("--max-seconds", type=float, default=40.0, help="longest episode, s")
    tk.add_argument("--execute-steps", type=int, default=None,
                    help="policy actions run per chunk (default 8; 1 with --ensemble)")  # fmt: skip
    tk.add_argument("--ensemble", type=float, default=None, metavar="M",
                    help="the policy's chunks temporally ensembled, as lima eval --ensemble")  # fmt: skip
    tk.add_argument("--image-size", type=int, default=None, help="camera px (default: the policy's)")
    tk.add_argument("--disturbances", default="none", help=f"the expert's: {DISTURBANCES}")


def _add_check(sub) -> None:
    k = sub.add_parser("check", help="open-loop check: a run's chunks on recorded frames vs holding still")
    k.add_argument("--policy", type=Path, required=True, help="lima train run folder")
    k.add_argument("--data", type=Path, required=True, help="folder of episode files (its training data)")
    k.add_argument("--samples", type=int, default=32, help="frames to sample")
    k.add_argument("--seed", type=int, default=0)


def _add_export(sub) -> None:
    x = sub.add_parser("export", help="a run's policy as shipped: fp16 weights, config, stats, its card")
    x.add_argument("--policy", type=Path, required=True, help="lima train run folder")
    x.add_argument("--out", type=Path, required=True, help="the shipped policy's folder")
    x.add_argument("--task", default="stack_cup", help="the task it was trained for")
    x.add_argument("--execute-steps", type=int, default=None,
                   help="how it is rolled out: actions per chunk (default 8; 1 with --ensemble)")  # fmt: skip
    x.add_argument("--ensemble", type=float, default=None, metavar="M", help="rolled out ensembled, as eval")
    x.add_argument("--recipe", default="", help="the data recipe and training command, for the card")
    x.add_argument("--measured", default="", help="what it scored and where that is written, for the card")


def _add_baseline_train(sub) -> None:
    b = sub.add_parser("baseline-train", help="train a LeRobot baseline (ACT, Diffusion) on episodes")
    b.add_argument("--data", type=Path, required=True, help="folder of episode files")
    b.add_argument("--policy", choices=["act", "diffusion"], default="act", help="LeRobot policy type")
    b.add_argument("--out", type=Path, required=True, help="run folder (dataset/, train/, baseline.json)")
    b.add_argument("--steps", type=int, default=20_000)
    b.add_argument("--batch-size", type=int, default=8)
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--device", default="cpu", help="torch device LeRobot trains on")
    b.add_argument("--workers", type=int, default=0, help="LeRobot dataloader workers")
    b.add_argument("--lerobot-arg", action="append", default=[], help="extra lerobot_train option (repeat)")


def _add_dashboard(sub) -> None:
    db = sub.add_parser("dashboard", help="open the browser dashboard (viser): episodes, rollouts")
    db.add_argument("--episodes", type=Path, help="folder of episode files to browse")
    db.add_argument("--policy", type=Path, help="trained run folder for rollouts on the simulated rig")
    db.add_argument("--task", default="stack_cup", help="simulated task of the rollouts")
    db.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback only)")
    db.add_argument("--port", type=int, default=8080)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    commands = {"train": _cmd_train, "eval": _cmd_eval, "takeover": _cmd_takeover, "check": _cmd_check,
                "baseline-train": _cmd_baseline_train, "dashboard": _cmd_dashboard,
                "demo": _cmd_demo, "export": _cmd_export}  # fmt: skip
    return run_command(commands[args.command], args)


def _cmd_train(args: argparse.Namespace) -> int:
    from lima.episode_weights import parse_episode_weight
    from lima.trainer import TrainConfig, train

    adopt = None if args.tokenizer_from is None else str(args.tokenizer_from)
    weights = tuple(parse_episode_weight(w) for w in args.episode_weight)
    tc = TrainConfig(steps=args.steps, batch_size=args.batch_size, peak_lr=args.lr,
                     warmup_steps=args.warmup, num_workers=args.workers, seed=args.seed,
                     tokenizer_steps=args.tokenizer_steps, joint_tokenizer=args.joint_tokenizer,
                     tokenizer_from=adopt, max_minutes=args.max_minutes, schedule=args.schedule,
                     episode_weights=weights)  # fmt: skip
    run = train(args.data, args.out, args.preset, tc, resume=args.resume)
    print(f"trained: {run}")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from workflows.open_loop import open_loop_check

    report = open_loop_check(args.policy, args.data, args.samples, args.seed)
    print(report.format_table())
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from lima.checkpoint import export_checkpoint
    from workflows.shipped_policy import ShippedCard

    card = ShippedCard(task=args.task, execute_steps=_execute_steps(args), ensemble=args.ensemble,
                       trained_from=str(args.policy), recipe=args.recipe, measured=args.measured)  # fmt: skip
    out = export_checkpoint(args.policy, args.out, card.to_json())
    size = sum(f.stat().st_size for f in out.iterdir()) / 2**20
    print(f"exported: {out} ({size:.1f} MiB)")
    return 0


def _cmd_baseline_train(args: argparse.Namespace) -> int:
    from workflows.lerobot_baseline import train_baseline_from_episodes

    model = train_baseline_from_episodes(
        args.data, args.out, args.policy, steps=args.steps, batch_size=args.batch_size,
        seed=args.seed, device=args.device, num_workers=args.workers, extra_args=args.lerobot_arg,
    )  # fmt: skip
    print(f"trained: {model}")
    return 0


def _cmd_dashboard(args: argparse.Namespace) -> int:
    from dashboard.config import DashboardConfig
    from workflows.dashboard_session import serve

    serve(DashboardConfig(host=args.host, port=args.port), episodes=args.episodes, policy=args.policy,
          task=args.task)  # fmt: skip
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    import dataclasses

    from workflows.demo import DemoConfig, run_demo

    config = DemoConfig.quick(args.out, args.seed) if args.quick else DemoConfig(out=args.out, seed=args.seed)
    given = {"episodes": args.episodes, "train_minutes": args.train_minutes, "eval_trials": args.trials}
    config = dataclasses.replace(config, **{k: v for k, v in given.items() if v is not None})
    result = run_demo(config)
    if args.dashboard:
        from dashboard.config import DashboardConfig
        from workflows.dashboard_session import serve

        serve(DashboardConfig(host=args.host, port=args.port), episodes=args.out / "episodes",
              policy=args.out / "run", task=config.task)  # fmt: skip
    return 0 if result.train_steps > 0 else 1


def _execute_steps(args: argparse.Namespace) -> int:
    """--execute-steps as given, else 8 (1 with --ensemble, which asks for a chunk every step)."""
    if args.execute_steps is not None:
        return args.execute_steps
    return 1 if args.ensemble is not None else 8


def _cmd_takeover(args: argparse.Namespace) -> int:
    from teleop.experts import Disturbances
    from workflows.eval_policies import choose_policy
    from workflows.takeover import TakeoverConfig, record_takeovers

    disturbances = Disturbances.named(args.disturbances)
    if args.policy == "scripted" or args.policy.startswith("replay:"):
        raise ConfigError("--policy must be a trained policy (RUN or lerobot:RUN)")
    choice = choose_policy(args.policy, args.task)
    config = TakeoverConfig(
        task=args.task, episodes=args.episodes, seed=args.seed, policy_seconds=tuple(args.policy_seconds),
        max_seconds=args.max_seconds, execute_steps=_execute_steps(args), ensemble=args.ensemble,
        image_size=args.image_size or choice.image_size or 128, disturbances=disturbances,
        cue_seconds=args.cue_seconds,
    )  # fmt: skip
    results = record_takeovers(choice.make, args.out, config)
    ok = sum(r.success for r in results)
    print(f"[takeover] {len(results)} corrections in {args.out}, {ok} ending in success")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from teleop.experts import Disturbances
    from workflows.eval_policies import choose_policy
    from workflows.evaluate import EvalConfig, evaluate

    disturbances = Disturbances.named(args.disturbances)
    choice = choose_policy(args.policy, args.task, disturbances, sampling_noise=args.sampling_noise,
                           asynchronous=False if args.sync else None)  # fmt: skip
    size = args.image_size or choice.image_size or 128
    execute_steps, ensemble = _execute_steps(args), args.ensemble
    card = Path(args.policy) / "policy.json"
    if card.is_file() and args.execute_steps is None and args.ensemble is None:
        from workflows.shipped_policy import load_card

        shipped = load_card(card.parent)  # a shipped policy runs as it was measured unless told otherwise
        execute_steps, ensemble = shipped.execute_steps, shipped.ensemble
    config = EvalConfig(
        task=args.task, trials=args.trials, seed=args.seed, max_seconds=args.max_seconds,
        execute_steps=execute_steps, ensemble=ensemble, image_size=size, video_trials=args.video_trials,
    )  # fmt: skip
    name = Path(args.policy.split(":", 1)[-1]).name or args.policy
    out = args.out or Path("runs/eval") / f"{name}-{args.task}{'-real' if args.rig == 'real' else ''}"
    if args.rig == "real":
        if args.rig_file is None or args.policy == "scripted" or args.policy.startswith("replay:"):
            raise ConfigError(
                "--rig real needs --rig-file RIG.yaml and a trained policy (RUN or lerobot:RUN)"
            )
        from robots.real_rig import open_rig
        from workflows.evaluate_real import evaluate_on_rig

        with open_rig(args.rig_file) as rig:
            report = evaluate_on_rig(rig, choice.make, out, config)
    else:
        report = evaluate(choice.make, out, config, seeds=choice.seeds)
    print()
    print(report.format_tables())
    print(f"\nreport: {out / 'report.json'}  videos: {out / 'videos'}  per-trial logs: {out / 'trials'}")
    return 0


if __name__ == "__main__":  # python -m workflows.lima_cli (torchrun needs a module)
    sys.exit(main())
