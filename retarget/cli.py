"""``lima-retarget``: operator calibration and retargeting checks. Thin wiring over the library."""

from __future__ import annotations

import argparse
import sys

PENDING = {
    "calibrate": "guided per-operator calibration (issue #3)",
    "check": "replaying a recording through the retargeter (issue #3)",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lima-retarget", description="Calibrate operators and check retargeting."
    )
    sub = p.add_subparsers(dest="command", required=True)
    for name, what in PENDING.items():
        sub.add_parser(name, help=f"{what} (not yet available)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    print(f"lima-retarget {args.command}: {PENDING[args.command]} is not implemented yet.", file=sys.stderr)
    return 2
