"""Where corrections start: takeovers at a drawn time against takeovers on the expert's cue.

    python -m benchmarks.bench_takeover --policy policies/stack_cup --out runs/tk_bench \\
        --episodes 20 --seed 23000 --policy-seconds 20 20 --cue-seconds 2 0.5 --ensemble 0.01

A DAgger round (``lima takeover``) is only as useful as the states its corrections start from. With a
drawn takeover time the expert often steps in long after the policy went wrong, or where no correction
can finish (a cup knocked over); with ``--cue-seconds`` it steps in once its cue (``TaskExpert.
takeover_cue``: Stack Cup's cup resting on the blue cup in the hand) has held that long. For each cue
length given (on the same seeds) this records the episodes exactly as ``lima takeover`` does and
reads each one back: when and why the expert took
over, the cups' state then (tilt from upright, the red cup's horizontal distance from the blue one),
what the expert did, whether it ended in success, and how many labelled frames it gave.

Results: ``benchmarks/results/takeover_<task>.md`` / ``.json`` (``--results``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import h5py
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True, help="a trained policy (RUN or lerobot:RUN)")
    ap.add_argument("--out", type=Path, required=True, help="a new folder: cue_S/ holds each cue's episodes")
    ap.add_argument("--task", default="stack_cup")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=23000, help="episode i on seed S + i")
    ap.add_argument("--policy-seconds", type=float, nargs=2, default=(20.0, 20.0), metavar=("LO", "HI"))
    ap.add_argument("--cue-seconds", type=float, nargs="+", default=[2.0], metavar="S",
                    help="as lima takeover, one run per value on the same seeds")  # fmt: skip
    ap.add_argument("--max-seconds", type=float, default=40.0)
    ap.add_argument("--ensemble", type=float, default=None, metavar="M", help="as lima takeover")
    ap.add_argument("--results", type=Path, default=None, help="results stem")
    args = ap.parse_args()
    if args.results is None:
        args.results = Path("benchmarks/results") / f"takeover_{args.task}"

    from workflows.eval_policies import choose_policy
    from workflows.machine import describe
    from workflows.takeover import TakeoverConfig, record_takeovers

    if args.out.exists() and any(args.out.iterdir()):
        sys.exit(f"{args.out} is not empty: give an empty or new folder")
    choice = choose_policy(args.policy, args.task)
    runs = []
    for cue in args.cue_seconds:
        config = TakeoverConfig(
            task=args.task, episodes=args.episodes, seed=args.seed, policy_seconds=tuple(args.policy_seconds),
            max_seconds=args.max_seconds, execute_steps=1 if args.ensemble is not None else 8,
            ensemble=args.ensemble, image_size=choice.image_size or 128, cue_seconds=cue,
        )  # fmt: skip
        t0 = time.perf_counter()
        results = record_takeovers(choice.make, args.out / f"cue_{cue:g}", config)
        minutes = (time.perf_counter() - t0) / 60
        runs.append(
            {"cue_seconds": cue, "minutes": minutes, "episodes": [_row(r, 1 / config.fps) for r in results]}
        )
    _write(args, runs, describe())


def _tilt_deg(quat_wxyz: np.ndarray) -> float:
    """A body's axis from the vertical, degrees, from its (w, x, y, z) orientation."""
    _, x, y, _ = quat_wxyz
    return float(np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))))


def _row(res, dt_s: float) -> dict:
    """One correction, read back from its episode file: the cups at the takeover frame."""
    from recorder import schema

    with h5py.File(res.path, "r") as f:
        names = json.loads(f.attrs[schema.OBJECT_NAMES])
        poses = f[f"{schema.FRAMES}/{schema.OBJECT_POSES}"][res.takeover_frame]  # (K, 7) xyz, wxyz
    at = dict(zip(names, poses, strict=True))
    row = {
        "seed": res.seed, "takeover_s": round(res.takeover_frame * dt_s, 2), "cue": res.cue,
        "frames": res.frames, "labelled_frames": res.frames - res.takeover_frame,
        "success": bool(res.success), "done_before_takeover": bool(res.done_before_takeover),
        "notes": list(res.notes),
        "tilt_deg": {n: round(_tilt_deg(p[3:]), 1) for n, p in at.items()},
    }  # fmt: skip
    if {"cup_red", "cup_blue"} <= at.keys():
        row["cup_offset_cm"] = round(100 * float(np.hypot(*(at["cup_red"][:2] - at["cup_blue"][:2]))), 1)
    return row


def _kind(row: dict) -> str:
    if row["done_before_takeover"]:
        return "the policy had already succeeded"
    if row["cue"]:
        return "on the cue"
    if any(n.endswith("giving up") for n in row["notes"]):
        return "at the drawn time, a cup knocked over"
    return "at the drawn time"


def _write(args, runs: list[dict], machine: dict) -> None:
    cmd = "python -m benchmarks.bench_takeover " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    args.results.parent.mkdir(parents=True, exist_ok=True)
    doc = {"command": cmd, "machine": machine, "runs": runs}
    args.results.with_suffix(".json").write_text(json.dumps(doc, indent=2))
    lines = [
        f"# Takeovers on `{args.task}` (simulation): where the corrections start",
        "",
        f"Machine: {machine['cpu']}, {machine['logical_cpus']} logical CPUs, no GPU; "
        f"torch {machine.get('torch')}.",
        f"Command: `{cmd}` ({sum(r['minutes'] for r in runs):.1f} min).",
        f"The policy `{args.policy}` drives each episode for U({args.policy_seconds[0]:g}, "
        f"{args.policy_seconds[1]:g}) s or until the expert's cue has held S s, then the scripted expert, "
        f"up to {args.max_seconds:g} s in all; seeds {args.seed}..{args.seed + args.episodes - 1}, the "
        "same for every S.",
        "",
        "| cue held (S, s) | taken over | episodes | ended in success | labelled frames, mean |",
        "|---|---|---|---|---|",
    ]
    for run in runs:
        kinds: dict[str, list[dict]] = {}
        for row in run["episodes"]:
            kinds.setdefault(_kind(row), []).append(row)
        for kind, group in kinds.items():
            ok = sum(r["success"] for r in group)
            mean = np.mean([r["labelled_frames"] for r in group])
            lines.append(
                f"| {run['cue_seconds']:g} | {kind} | {len(group)} | {ok} / {len(group)} | {mean:.0f} |"
            )
    for run in runs:
        lines += [
            "",
            f"## Cue held {run['cue_seconds']:g} s ({run['minutes']:.1f} min)",
            "",
            "| seed | taken over at (s) | cue | red / blue tilt (deg) | red from blue, horizontal (cm) "
            "| success | expert |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in run["episodes"]:
            tilt = " / ".join(f"{t:.0f}" for t in r["tilt_deg"].values())
            lines.append(
                f"| {r['seed']} | {r['takeover_s']:.1f} | {'yes' if r['cue'] else '-'} | {tilt} | "
                f"{r.get('cup_offset_cm', '-')} | {'yes' if r['success'] else 'no'} | "
                f"{'; '.join(r['notes']) or ('already done' if r['done_before_takeover'] else '-')} |"
            )
    args.results.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
