"""``python -m robots``: export the rig's descriptions, list tasks."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from robots.errors import DescriptionError, UnknownTaskError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m robots", description="Robot descriptions of the LiMA rig.")
    sub = p.add_subparsers(dest="command", required=True)
    ex = sub.add_parser("export", help="write the rig as MJCF and each arm+hand as URDF")
    ex.add_argument("--out", type=Path, required=True, help="output folder")
    ex.add_argument("--task", default=None, help="also add this task's objects to rig.xml (e.g. stack_cup)")
    ex.add_argument(
        "--hand-model", type=Path, default=None,
        help="folder of the vendor's official SharpaWave model (holds left_/right_sharpa_wave/); "
        "default: the generated hand",
    )  # fmt: skip
    sub.add_parser("tasks", help="list the registered simulated tasks")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "export":
            from robots.export import export_rig
            from robots.rig_description import RigDescription

            desc = RigDescription(hand_model_dir=args.hand_model)
            for path in export_rig(args.out, desc, task=args.task):
                print(path)
        elif args.command == "tasks":
            from robots.tasks import make_task, task_names

            for name in task_names():
                t = make_task(name)
                print(f"{name}: {t.instruction}  stages: {', '.join(t.stages)}")
    except (DescriptionError, UnknownTaskError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
