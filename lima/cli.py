"""``lima``: train, eval, demo and dashboard. Thin wiring over the library APIs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

PENDING = {
    "eval": "closed-loop evaluation (issue #6)",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lima", description="LiMA: train, evaluate and demo the policy on the rig."
    )
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="run the main job on the simulated rig and write a report")
    d.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    d.add_argument("--seed", type=int, default=0, help="task initial-condition seed")
    d.add_argument("--image-size", type=int, default=224, help="camera resolution, px (square)")
    d.add_argument("--quick", action="store_true", help="smaller images and montage, for CI")
    t = sub.add_parser("train", help="train LiMA on recorded episodes")
    t.add_argument("--data", type=Path, required=True, help="folder of episode files")
    t.add_argument("--preset", choices=["tiny", "paper"], default="tiny")
    t.add_argument("--out", type=Path, required=True, help="run folder (checkpoints, logs, curves)")
    t.add_argument("--steps", type=int, default=2000)
    t.add_argument("--batch-size", type=int, default=8)
    t.add_argument("--lr", type=float, default=1e-4, help="peak learning rate")
    t.add_argument(
        "--warmup",
        type=int,
        default=None,
        help="warm-up steps (default: the paper's 2.5K, capped at 5%% of --steps)",
    )
    t.add_argument("--workers", type=int, default=2)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", action="store_true")
    e = sub.add_parser("eval", help="evaluate a policy in closed loop (not yet available)")
    e.add_argument("--policy")
    e.add_argument("--task", default="stack_cup")
    db = sub.add_parser("dashboard", help="open the browser dashboard (viser): episodes, rollouts")
    db.add_argument("--episodes", type=Path, help="folder of episode files to browse")
    db.add_argument("--policy", type=Path, help="trained run folder for rollouts on the simulated rig")
    db.add_argument("--task", default="stack_cup", help="simulated task of the rollouts")
    db.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback only)")
    db.add_argument("--port", type=int, default=8080)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in PENDING:
        print(f"lima {args.command}: {PENDING[args.command]} is not implemented yet.", file=sys.stderr)
        return 2
    if args.command == "train":
        from lima.trainer import TrainConfig, train
        from recorder.errors import EpisodeFormatError

        warmup = args.warmup if args.warmup is not None else min(2500, max(1, args.steps // 20))
        decay = min(40_000, max(warmup + 1, args.steps))
        tc = TrainConfig(steps=args.steps, batch_size=args.batch_size, peak_lr=args.lr, warmup_steps=warmup,
                         decay_steps=decay, num_workers=args.workers, seed=args.seed)  # fmt: skip
        try:
            run = train(args.data, args.out, args.preset, tc, resume=args.resume)
        except (EpisodeFormatError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"trained: {run}")
        return 0
    if args.command == "dashboard":
        from dashboard.config import DashboardConfig
        from dashboard.session import serve

        try:
            config = DashboardConfig(host=args.host, port=args.port)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        serve(config, episodes=args.episodes, policy=args.policy, task=args.task)
        return 0
    if args.command == "demo":
        from lima.demo import DemoConfig, run_demo

        size = 96 if args.quick else args.image_size
        rows = 4 if args.quick else 8
        result = run_demo(DemoConfig(out=args.out, seed=args.seed, image_size=size, montage_rows=rows))
        return 0 if result.control_steps > 0 else 1
    return 2
