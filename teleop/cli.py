"""``lima-teleop``: record sessions, replay, recover, inspect, export. Thin wiring over the library."""

from __future__ import annotations

import argparse
import sys

PENDING = {
    "record": "the teleoperation/recording loop (issues #3, #4)",
    "replay": "episode replay (issue #4)",
    "recover": "crash recovery of partial episodes (issue #4)",
    "inspect": "episode validation and summaries (issue #4)",
    "export": "LeRobotDataset export (issue #4)",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lima-teleop", description="Teleoperate the rig and record demonstrations."
    )
    sub = p.add_subparsers(dest="command", required=True)
    for name, what in PENDING.items():
        sub.add_parser(name, help=f"{what} (not yet available)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    print(f"lima-teleop {args.command}: {PENDING[args.command]} is not implemented yet.", file=sys.stderr)
    return 2
