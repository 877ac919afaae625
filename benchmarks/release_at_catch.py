"""Would letting go where the cup caught have stacked it? A counterfactual replay of failed Stack Cup trials.

    python -m benchmarks.release_at_catch runs/eval/true_positions [--seconds 4]

A red cup lowered a few millimetres off the blue cup's axis catches on the blue wall above the deep nest
(about 7 mm higher per millimetre off, ``CupGeometry.nest_height``). The expert always aligns to 4 mm
before lowering, so its demonstrations open the hand only at the deep nest; a policy whose cup caught
higher up has never seen that state end in letting go. This replays each failed trial's logged targets on
its seed (the simulation is deterministic: the replayed cups match the log, which is checked) up to the
deepest point its cup reached in the 3 s after it first sank below the blue rim within ``--near`` cm of
the axis, then holds the arm there and opens the right hand over 1 s, as the expert does, and judges the
stack ``--seconds`` later. "Stacked" is the task's P2 (nested, aligned, upright); "success" also needs the
hand off the cup, which a held arm may still touch (the expert backs away; this replay does not move).

The trial folder is a ``lima eval`` output (``trials/trial_NNN.npz`` and ``report.json``, whose trials
name their seeds).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from workflows.stack_cup_grasps import catch_step

OPEN_SECONDS = 1.0  # the expert opens the hand over 1 s: snapping it open knocks the cups


class CatchReplay(NamedTuple):
    trial: str
    seed: int
    step: int | None  # where it caught (the replay opened the hand after it); None: it never sank in
    t_s: float | None  # that step's time in the trial, s
    offset_cm: float | None  # cup axes' horizontal offset there
    above_rim_cm: float | None  # the red cup's bottom above the blue rim there (negative: inside)
    replay_error_cm: float | None  # the replayed red cup against the logged one at that step
    stacked: bool | None
    success: bool | None


def replay(eval_dir: Path, seconds: float = 4.0, near_cm: float = 1.5) -> list[CatchReplay]:
    from robots.layout import RIGHT_HAND
    from robots.sim_rig import SimRig, SimRigConfig
    from robots.tasks.stack_cup import BASE, PICK
    from robots.tasks.stack_cup_script import closed_hand

    report = json.loads((eval_dir / "report.json").read_text())
    files = sorted((eval_dir / "trials").glob("trial_*.npz"))
    if len(files) != len(report["trials"]):
        raise SystemExit(f"{eval_dir}: {len(files)} trial logs for {len(report['trials'])} trials")
    fps = float(report["config"]["fps"])
    out = []
    with SimRig(SimRigConfig(fps=fps, task="stack_cup", render=False)) as rig:
        height = rig.task.cup.height  # type: ignore[union-attr]
        for f, trial in zip(files, report["trials"], strict=True):
            if trial["success"]:
                continue
            d = np.load(f)
            names = [str(n) for n in d["object_names"]]
            poses = d["objects"].reshape(len(d["t"]), len(names), 7)
            red, blue = poses[:, names.index(PICK), :3], poses[:, names.index(BASE), :3]
            k = catch_step(red, blue, height, near_cm, fps)
            seed = int(trial["seed"])
            if k is None:
                out.append(CatchReplay(f.stem, seed, None, None, None, None, None, None, None))
                continue
            rig.reset(seed)
            action = d["action"]  # (N, 56) the targets the rig got
            for j in range(k + 1):
                rig.command(action[j])
                rig.step()
            error = 100 * float(np.abs(rig.object_poses()[PICK][:3] - red[k]).max())
            hold = action[k].copy()
            closed, opened = hold[RIGHT_HAND].copy(), closed_hand(0.0)
            n_open = round(OPEN_SECONDS * fps)
            for j in range(round(seconds * fps)):
                s = min(1.0, (j + 1) / n_open)
                a = hold.copy()
                a[RIGHT_HAND] = (1 - s) * closed + s * opened
                rig.command(a)
                rig.step()
            status = rig.task_status()
            out.append(
                CatchReplay(
                    trial=f.stem,
                    seed=seed,
                    step=k,
                    t_s=float(d["t"][k] - d["t"][0]),
                    offset_cm=100 * float(np.hypot(*(red[k, :2] - blue[k, :2]))),
                    above_rim_cm=100 * float(red[k, 2] - blue[k, 2] - height),
                    replay_error_cm=error,
                    stacked=bool(status.stages["stack_cup"]),
                    success=bool(status.success),
                )
            )
    return out


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def format_table(rows: list[CatchReplay]) -> str:
    lines = [
        "| trial | seed | caught at (s) | offset (cm) | above rim (cm) | replay error (cm) | stacked "
        "| success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        t = "never sank in" if r.t_s is None else f"{r.t_s:.1f}"
        yes = {None: "-", True: "yes", False: "no"}
        lines.append(
            f"| {r.trial} | {r.seed} | {t} | {_fmt(r.offset_cm)} | {_fmt(r.above_rim_cm)} | "
            f"{_fmt(r.replay_error_cm)} | {yes[r.stacked]} | {yes[r.success]} |"
        )
    stacked = sum(bool(r.stacked) for r in rows)
    lines.append(f"\n{stacked} of {len(rows)} failed trials stack when the hand opens where the cup caught.")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dir", type=Path, help="a lima eval output folder (trials/ and report.json)")
    ap.add_argument("--seconds", type=float, default=4.0, help="judged this long after opening starts")
    ap.add_argument("--near", type=float, default=1.5, help="sunk in within this many cm of the axis")
    a = ap.parse_args()
    print(format_table(replay(a.eval_dir, a.seconds, a.near)))


if __name__ == "__main__":
    main()
