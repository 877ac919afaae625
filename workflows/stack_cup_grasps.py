"""What happened to the red cup in each Stack Cup trial of an evaluation, read from its trial logs.

    .venv/bin/python -m workflows.stack_cup_grasps runs/pq/lr1e3_12000/eval [--demos runs/pq/demos]

For every trial that grasped (P1), the table gives:
- when the cup was first lifted;
- when the commanded right hand opened again (its 22 finger targets summed under ``--open-below`` rad);
- how high the cup was and how far it was from the blue cup's axis at those two moments;
- the cup's highest lift and its closest offset after the grasp;
- where the right wrist was relative to the cup when it lifted (forward kinematics of the logged state),
  whose spread over the trials says how varied the grasps were (the steady expert's hardly vary);
- how high the cup was when it had first been carried ``CARRIED_CM`` sideways from where it was lifted:
  the expert lifts to about 12.5 cm and then carries, over the blue cup's 8.5 cm rim; a policy that
  blends the lift into the carry (averaging when to start it) cuts the corner into the blue cup's side;
- how far the cup's bottom was above the blue cup's rim when the cups' axes first came within
  ``ARRIVE_CM`` of each other (the arrival clearance): the expert aligns the cups about 4.5 cm above the
  rim and then lowers straight down; a cup that arrives lower meets the rim while still off the axis,
  wedges there, and tips when the hand lets go;
- over all trials, whether the cup was taken to where the blue cup is: the cup's position where the
  hand opened (or at the end), fitted on the blue cup's and the red cup's start positions. A slope of 1
  on the blue cup means the policy goes where the blue cup is; 0 means its target ignores it.

With ``--demos`` it prints the same for the recorded expert episodes, which shows how long the
demonstrator keeps the hand closed. SR and PSR do not say why a grasped cup never got stacked; this does.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.errors import ConfigError
from robots.layout import RIGHT_HAND
from robots.tasks.stack_cup import BASE, PICK, StackCup
from robots.wrist_positions import WristPositions
from workflows.errors import InputNotFoundError


@dataclass
class Grasp:
    name: str
    t_grasp: float  # s, first step with the cup lifted (P1 reached, or the lift height for demos)
    t_open: float | None  # s, first step after it with the hand commanded open; None: kept closed
    height_grasp_cm: float
    offset_grasp_cm: float
    height_open_cm: float | None
    offset_open_cm: float | None
    highest_cm: float
    closest_cm: float  # closest horizontal offset between the cup axes after the grasp
    wrist_cup_cm: tuple[float, float, float] | None = None  # right wrist site - cup, at the grasp
    placed_xy: tuple[float, float] | None = None  # the cup where the hand opened (else at the end), m
    blue_xy: tuple[float, float] | None = None  # the blue cup at the start, m
    start_xy: tuple[float, float] | None = None  # the red cup at the start, m
    carry_height_cm: float | None = None  # its height when first CARRIED_CM sideways of the lift; None: never
    # its bottom above the blue cup's rim when the axes first came within ARRIVE_CM after the lift (None:
    # never)
    arrive_clearance_cm: float | None = None


# how far sideways of where it was lifted the cup counts as carried (the carry height is read there)
CARRIED_CM = 3.0
# how close the cups' axes come for the red cup to count as over the blue one (the arrival clearance)
ARRIVE_CM = 2.0


def grasp_of(
    name: str, t, action, red_xyz, blue_xyz, lifted, open_below: float, wrist_xyz=None
) -> Grasp | None:
    """The grasp in one trial or episode: (N,) times, (N, 56) actions, (N, 3) cup positions, (N,) mask,
    and optionally (N, 3) right wrist-site positions."""
    if not lifted.any():
        return None
    i = int(np.argmax(lifted))
    offset = np.linalg.norm(red_xyz[:, :2] - blue_xyz[:, :2], axis=1)
    z0 = red_xyz[0, 2]
    opened = np.flatnonzero(action[i:, RIGHT_HAND].sum(axis=1) < open_below)
    j = i + int(opened[0]) if len(opened) else None
    carried = np.flatnonzero(np.linalg.norm(red_xyz[i:, :2] - red_xyz[i, :2], axis=1) > CARRIED_CM / 100)
    carry_height = 100 * float(red_xyz[i + carried[0], 2] - z0) if len(carried) else None
    arrived = np.flatnonzero(offset[i:] < ARRIVE_CM / 100)
    rim_z = blue_xyz[:, 2] + StackCup().cup.height  # the blue cup's rim (its frame is at its bottom)
    clearance = 100 * float(red_xyz[i + arrived[0], 2] - rim_z[i + arrived[0]]) if len(arrived) else None
    return Grasp(
        name=name,
        t_grasp=float(t[i] - t[0]),
        t_open=None if j is None else float(t[j] - t[0]),
        height_grasp_cm=100 * float(red_xyz[i, 2] - z0),
        offset_grasp_cm=100 * float(offset[i]),
        height_open_cm=None if j is None else 100 * float(red_xyz[j, 2] - z0),
        offset_open_cm=None if j is None else 100 * float(offset[j]),
        highest_cm=100 * float(red_xyz[:, 2].max() - z0),
        closest_cm=100 * float(offset[i:].min()),
        wrist_cup_cm=None if wrist_xyz is None else tuple(100 * (wrist_xyz[i] - red_xyz[i])),
        placed_xy=tuple(red_xyz[-1 if j is None else j, :2]),
        blue_xy=tuple(blue_xyz[0, :2]),
        start_xy=tuple(red_xyz[0, :2]),
        carry_height_cm=carry_height,
        arrive_clearance_cm=clearance,
    )


# after the red cup first sinks into the blue one, its deepest point within this long is where it caught
WINDOW_SECONDS = 3.0


def catch_step(
    red: np.ndarray, blue: np.ndarray, cup_height: float, near_cm: float, fps: float
) -> int | None:
    """The step a trial's red cup caught: (N, 3) cup bottoms -> the deepest step within ``WINDOW_SECONDS``
    of the first one below the blue rim and within ``near_cm`` of its axis; None if there is none."""
    offset = 100 * np.hypot(*(red[:, :2] - blue[:, :2]).T)
    above = red[:, 2] - blue[:, 2] - cup_height
    lifted = np.flatnonzero(red[:, 2] > red[0, 2] + cup_height)  # carried over a rim's height first
    if not len(lifted):
        return None
    k0 = int(lifted[0])
    inside = np.flatnonzero((above[k0:] < 0) & (offset[k0:] < near_cm))
    if not len(inside):
        return None
    first = k0 + int(inside[0])
    window = np.arange(first, min(len(red), first + round(WINDOW_SECONDS * fps)))
    return int(window[np.argmin(above[window])])


def trial_grasps(eval_dir: Path, open_below: float) -> tuple[int, list[Grasp]]:
    """(number of trials, the grasps) of an evaluation folder's ``trials/trial_NNN.npz``."""
    files = sorted((eval_dir / "trials").glob("trial_*.npz"))
    if not files:
        raise InputNotFoundError(f"no trial logs under {eval_dir / 'trials'}")
    wrists = WristPositions()
    out = []
    for f in files:
        d = np.load(f)
        names = [str(n) for n in d["object_names"]]
        if PICK not in names or BASE not in names:
            raise ConfigError(f"{f} holds no Stack Cup objects (has {names})")
        poses = d["objects"].reshape(len(d["t"]), len(names), 7)  # (N, K, 7) as in the episode files
        red, blue = poses[:, names.index(PICK), :3], poses[:, names.index(BASE), :3]
        stage = [str(s) for s in d["stage_names"]].index("grasp_cup")
        wrist = wrists.positions(d["state"])["right"]
        g = grasp_of(f.stem, d["t"], d["action"], red, blue, d["stages"][:, stage], open_below, wrist)
        if g is not None:
            out.append(g)
    return len(files), out


def demo_grasps(demos: Path, open_below: float) -> list[Grasp]:
    """The same for recorded episodes (their object poses, in the file's ``object_names`` order)."""
    import json

    import h5py

    wrists = WristPositions()
    out = []
    for f in sorted(demos.glob("*.h5")):
        with h5py.File(f, "r") as h:
            if "object_poses" not in h["frames"]:
                raise ConfigError(f"{f} has no /frames/object_poses (recorded off the simulated rig?)")
            names = json.loads(h.attrs["object_names"])
            action, poses, t_ns = h["frames/action"][:], h["frames/object_poses"][:], h["frames/t_ns"][:]
            state = h["frames/state"][:]
        red, blue = poses[:, names.index(PICK), :3], poses[:, names.index(BASE), :3]
        t = (t_ns - t_ns[0]) * 1e-9
        lifted = red[:, 2] - red[0, 2] >= StackCup.lift_height  # P1's height (no contacts recorded)
        g = grasp_of(f.stem, t, action, red, blue, lifted, open_below, wrists.positions(state)["right"])
        if g is not None:
            out.append(g)
    return out


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def _fmt_xyz(v: tuple[float, float, float] | None) -> str:
    return "-" if v is None else ", ".join(f"{x:.1f}" for x in v)


def format_table(grasps: list[Grasp]) -> str:
    lines = [
        "| trial | grasp (s) | opened (s) | held (s) | height at open (cm) | offset at open (cm) "
        "| highest (cm) | closest (cm) | arrival clearance (cm) | wrist - cup at grasp (cm) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for g in grasps:
        held = None if g.t_open is None else g.t_open - g.t_grasp
        lines.append(
            f"| {g.name} | {g.t_grasp:.1f} | {_fmt(g.t_open)} | {_fmt(held)} | {_fmt(g.height_open_cm)} "
            f"| {_fmt(g.offset_open_cm)} | {g.highest_cm:.1f} | {g.closest_cm:.1f} "
            f"| {_fmt(g.arrive_clearance_cm)} | {_fmt_xyz(g.wrist_cup_cm)} |"
        )
    return "\n".join(lines)


def target_fit(grasps: list[Grasp]) -> str:
    """Per axis, the placed cup's position fitted as a * blue + b * red start + c (least squares)."""
    rows = [g for g in grasps if g.placed_xy is not None]
    if len(rows) < 5:
        return ""
    placed, blue, start = (
        np.array([getattr(g, k) for g in rows]) for k in ("placed_xy", "blue_xy", "start_xy")
    )
    out = []
    for ax, name in enumerate("xy"):
        A = np.c_[blue[:, ax], start[:, ax], np.ones(len(rows))]
        (a, b, _), *_ = np.linalg.lstsq(A, placed[:, ax], rcond=None)
        out.append(f"{name} {a:.2f} (red start {b:.2f})")
    return "placed cup vs the blue cup, slope " + ", ".join(out)


def summary(grasps: list[Grasp]) -> str:
    held = [g.t_open - g.t_grasp for g in grasps if g.t_open is not None]
    high = [g.highest_cm for g in grasps]
    parts = [f"{len(grasps)} grasped"]
    if high:
        parts.append(f"highest lift {min(high):.1f}-{max(high):.1f} cm")
    carry = np.array([g.carry_height_cm for g in grasps if g.carry_height_cm is not None])
    if len(carry):
        rim = 100 * StackCup().cup.height
        parts.append(
            f"carried {CARRIED_CM:g} cm sideways in {len(carry)} at a median height of "
            f"{np.median(carry):.1f} cm, {int((carry < rim).sum())} below the blue cup's rim ({rim:.1f} cm)"
        )
    arrive = np.array([g.arrive_clearance_cm for g in grasps if g.arrive_clearance_cm is not None])
    if len(arrive):
        parts.append(
            f"came within {ARRIVE_CM:g} cm of the blue cup's axis in {len(arrive)}, at a median of "
            f"{np.median(arrive):.1f} cm above its rim (lowest {arrive.min():.1f})"
        )
    if held:
        off = [g.offset_open_cm for g in grasps if g.offset_open_cm is not None]
        parts.append(
            f"hand opened after {min(held):.1f}-{max(held):.1f} s in {len(held)}, "
            f"{min(off):.1f}-{max(off):.1f} cm from the blue cup's axis"
        )
    if grasps:
        closest = np.array([g.closest_cm for g in grasps])
        tol = 100 * StackCup.align_tol
        parts.append(
            f"closest offset median {np.median(closest):.1f} cm, {int((closest < tol).sum())} within "
            f"{tol:.1f} cm (P2's tolerance)"
        )
    targeting = target_fit(grasps)
    if targeting:
        parts.append(targeting)
    offsets = np.array([g.wrist_cup_cm for g in grasps if g.wrist_cup_cm is not None])
    if len(offsets) > 1:
        sx, sy, sz = offsets.std(axis=0)
        parts.append(f"wrist - cup at the grasp spread (std) x {sx:.2f}, y {sy:.2f}, z {sz:.2f} cm")
    return ", ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dir", type=Path, help="a lima eval output folder (with trials/)")
    ap.add_argument("--demos", type=Path, default=None, help="recorded Stack Cup episodes to compare")
    ap.add_argument(
        "--open-below", type=float, default=6.0, help="right-hand targets summed under this, rad: open"
    )
    a = ap.parse_args()
    n, grasps = trial_grasps(a.eval_dir, a.open_below)
    print(f"{a.eval_dir}: {n} trials; {summary(grasps)}\n")
    print(format_table(grasps))
    if a.demos is not None:
        demos = demo_grasps(a.demos, a.open_below)
        print(f"\n{a.demos}: {summary(demos)}")


if __name__ == "__main__":
    main()
