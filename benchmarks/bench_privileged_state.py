"""Is it the views? A policy handed the objects' true positions, on the same demonstrations.

    python -m benchmarks.bench_privileged_state --data runs/sc/train --heldout runs/sc/heldout \\
        --minutes 3 --trials 40 --eval-seed 20000 --variants q q+qd q+qd+fk \\
        --results benchmarks/results/privileged_state_stack_cup

Every learned policy here grasps the cup and then fails to stack it, and the open question was whether
that is perception (the cups' positions read from three 128 px views through a frozen tokenizer) or what
the demonstrations teach. This benchmark removes perception: an MLP gets the cups' simulated positions
(xyz of each, read from the rig every call, as the episode files record them) with the measured joint
state, and predicts the chunk as the regression head does (K deltas to the current q for the joints
that move, normalized, L1), for a fixed wall clock on the same demonstrations. It is then rolled out
closed loop by the evaluator (no rendering: the policy needs no images), once per ``--executions``
entry: N actions per chunk, or ``ensM``, a chunk every step temporally ensembled
(``workflows.temporal_ensemble``); the same trained MLP for each, so they differ only in execution.

Variants (``--variants``, '+'-joined inputs beside the object positions):
- ``q``: the joint positions, as the regression head's state input;
- ``qd``: the measured joint velocities (recorded in every episode file);
- ``fk``: the right wrist's position by forward kinematics, and its offsets to both cups and theirs to
  each other (what the chunk must close, in the frame it is closed in);
- ``prev``: the joint target in force when the state was measured (the command sent before it, as the
  rig reports it in ``Observation.target``), as its offset to q. Where a hand closes on a cup or opens
  from it, the measured q stands still while the command moves: without the target the policy cannot
  see how far its own command has gone, and every chunk starts the motion again.

DAgger (``--dagger-rounds R``): perception removed, does data from the policy's own states close the
gap? Each round is HG-DAgger's, as ``benchmarks/bench_dagger.py`` runs it for the vision head: the last
round's MLP drives each of ``--takeovers`` episodes (seeds apart from the demonstrations' and the
trials') for a uniform draw from ``--policy-seconds``, the task's scripted expert takes over as the
policy left it and finishes (``workflows.takeover``, with its human-like disturbances), and the
corrections worth training on join the training frames, only those the expert drove: the task ended in
success, the expert did not give up, and the policy had not already finished the task. A new MLP
is trained from scratch on the demonstrations plus every kept correction for the same minutes and
evaluated on the same trial seeds. Round 0 is the variant's MLP on the demonstrations alone. The
corrections record small images (``--takeover-image-size``): nothing here reads them.

Results: ``--results`` stem, ``.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from workflows.eval_policy import EvalPolicy

INPUTS = ("q", "qd", "fk", "prev")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="demonstrations (simulated, object poses)")
    ap.add_argument("--heldout", type=Path, required=True, help="episodes never trained on: held-out loss")
    ap.add_argument("--task", default="stack_cup")
    ap.add_argument("--variants", nargs="+", default=["q", "q+qd", "q+qd+fk"])
    ap.add_argument("--minutes", type=float, default=3.0, help="optimizer-step minutes per variant")
    ap.add_argument("--chunk", type=int, default=32)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--eval-seed", type=int, default=20000, help="trial i on seed S + i")
    ap.add_argument("--execute-steps", type=int, default=8)
    ap.add_argument(
        "--executions", nargs="+", default=None, metavar="E",
        help="how each trained MLP is rolled out, a row each: N (N actions per chunk) or ensM (a chunk "
        "every step, temporally ensembled with weights exp(-M i): workflows.temporal_ensemble); the first "
        "drives the DAgger takeovers. Default: --execute-steps",
    )  # fmt: skip
    ap.add_argument("--seed", type=int, default=0, help="torch seed of every variant (a training repeat)")
    ap.add_argument(
        "--keep-rows", action="store_true",
        help="keep the results file's other rows (variant, seed, data, minutes, DAgger run), each naming its "
        "command",
    )  # fmt: skip
    ap.add_argument("--dagger-rounds", type=int, default=0, help="HG-DAgger rounds after round 0")
    ap.add_argument("--takeovers", type=int, default=60, help="corrections recorded per DAgger round")
    ap.add_argument("--takeover-seed", type=int, default=5000, help="round r records on seeds S + 1000 r + i")
    ap.add_argument("--policy-seconds", type=float, nargs=2, default=(4.0, 16.0), metavar=("LO", "HI"))
    ap.add_argument("--takeover-image-size", type=int, default=32, help="the corrections' camera images")
    ap.add_argument("--jobs", type=int, default=2, help="processes recording the corrections")
    ap.add_argument("--out", type=Path, default=Path("runs/privileged"), help="evaluation reports")
    ap.add_argument("--results", type=Path, required=True, help="results stem")
    args = _checked(ap, ap.parse_args())

    from recorder.dataset import EpisodeDataset, WindowConfig
    from workflows.machine import describe

    window = WindowConfig(chunk=args.chunk, future_offsets=(args.chunk,), image_size=None)
    train_ds, held_ds = EpisodeDataset(args.data, window), EpisodeDataset(args.heldout, window)
    command = "python -m benchmarks.bench_privileged_state " + shlex.join(sys.argv[1:])
    rows = []
    for variant in args.variants:
        for row in run_variant(args, variant, window, train_ds, held_ds):
            rows.append(
                {"variant": variant, "seed": args.seed, "data": str(args.data), "command": command} | row
            )
            print(f"[privileged] {variant} seed {args.seed} round {row['round']}: "
                  f"SR {row['summary']['SR']:.2f}", flush=True)  # fmt: skip
    path = args.results.with_suffix(".json")
    if args.keep_rows and path.is_file():
        made = {_key(r) for r in rows}
        old = json.loads(path.read_text())
        kept = [r for r in old["rows"] if _key(r) not in made]
        rows = [{"seed": 0, "command": old["command"], "data": old.get("data")} | r for r in kept] + rows
    commands = list(dict.fromkeys(r["command"] for r in rows))  # in the order they were first run
    rows.sort(key=lambda r: (commands.index(r["command"]), r.get("round", 0)))
    doc = {"command": command, "commands": commands, "machine": describe(), "data": str(args.data),
           "episodes": len(train_ds.episodes), "rows": rows}  # fmt: skip
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.with_suffix(".json").write_text(json.dumps(doc, indent=2, default=str))
    md = args.results.with_suffix(".md")
    notes = md.read_text().partition(NOTES)[2] if md.is_file() else ""
    md.write_text(format_results(args, doc) + (f"\n{NOTES}{notes}" if notes else ""))


# the results file's hand-written reading, which regenerating the table keeps
NOTES = "## What it says"


def _checked(ap: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.Namespace:
    """``args`` with ``executions`` parsed; a bad variant or execution is the parser's error."""
    from robots.errors import ConfigError
    from workflows.chunk_execution import parse_execution

    try:
        args.executions = [parse_execution(e) for e in args.executions or [str(args.execute_steps)]]
    except ConfigError as err:
        ap.error(f"--executions: {err}")
    for v in args.variants:
        parts = v.split("+")
        if "q" not in parts or not set(parts) <= set(INPUTS):
            ap.error(f"variant {v!r}: '+'-joined inputs from {INPUTS}, always with q")
    return args


def _key(row: dict) -> tuple:
    """A results row's identity: rows of other keys are kept with ``--keep-rows``."""
    after = row.get("policy_seconds")
    return (row["variant"], row.get("seed", 0), row.get("round", 0), row.get("execute_steps", 8),
            row.get("data"), None if after is None else tuple(after), row.get("minutes", 3.0),
            row.get("ensemble"), row.get("eval_seed", 20000))  # fmt: skip


class Features:
    """The MLP's input: q, then (with qd) the velocities, then the objects' xyz, then (with fk) the right
    wrist's position and its offsets to the two cups and theirs to each other, then (with prev) the
    target in force minus q."""

    def __init__(self, inputs: frozenset[str]):
        self.inputs = inputs
        self._wrists = None

    def __call__(self, q: np.ndarray, qd: np.ndarray, objects: np.ndarray, target: np.ndarray) -> np.ndarray:
        parts = [q] + ([qd] if "qd" in self.inputs else []) + [objects]
        if "fk" in self.inputs:
            if self._wrists is None:
                from robots.wrist_positions import WristPositions

                self._wrists = WristPositions()
            w = self._wrists.positions(q)["right"]  # (N, 3), world frame as the objects
            red, blue = objects[:, :3], objects[:, 3:6]
            parts += [w, w - red, w - blue, red - blue]
        if "prev" in self.inputs:
            parts.append(target - q)
        return np.concatenate(parts, axis=-1).astype(np.float32)


def windows(ds, features: Features, chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, F) inputs and (N, K, 56) relative chunks ``action[t + k] - q[t]`` of every labelled frame."""
    xs, ys = [], []
    for ep in ds.episodes:
        if ep.get("objects") is None or ep.get("velocity") is None:
            raise SystemExit(f"{ep['path']}: needs recorded object poses and velocities (simulation)")
        n, lf = ep["n"], ep["labels_from"]
        idx = np.minimum(np.arange(lf, n)[:, None] + np.arange(chunk)[None], n - 1)  # (N, K)
        q = ep["state"][lf:n]
        # the target in force at frame t: the command issued after frame t - 1 (the rig starts holding q)
        target = np.concatenate([ep["state"][:1], ep["action"][:-1]])[lf:n]
        xs.append(features(q, ep["velocity"][lf:n], ep["objects"][lf:n], target))
        ys.append(ep["action"][idx] - q[:, None])
    return np.concatenate(xs), np.concatenate(ys).astype(np.float32)


def run_variant(args, variant: str, window, train_ds, held_ds) -> list[dict]:
    """Round 0 on the demonstrations, then ``--dagger-rounds`` rounds each with its corrections (read
    with ``window``, as the demonstrations): a row per round."""
    from recorder.dataset import EpisodeDataset
    from workflows.evaluate import EvalConfig, evaluate

    features = Features(frozenset(variant.split("+")))
    x, y = windows(train_ds, features, args.chunk)
    xh, yh = windows(held_ds, features, args.chunk)
    folder = args.out / f"{variant.replace('+', '_')}_seed{args.seed}"
    rows, kept = [], []  # kept: the corrections' datasets so far
    counts, last_spec = {}, None  # counts: the corrections of every round so far
    for r in range(args.dagger_rounds + 1):
        if r > 0:  # the last round's MLP drives, the expert corrects
            new, made = record_corrections(args, r, last_spec, folder / f"round{r}")
            for key, v in made.items():
                counts[key] = counts.get(key, 0) + v
            if new is not None:
                kept.append(EpisodeDataset(new, window))
        parts = [windows(ds, features, args.chunk) for ds in kept]
        xr = np.concatenate([x] + [p[0] for p in parts])
        yr = np.concatenate([y] + [p[1] for p in parts])
        net, stats, steps, fit = fit_mlp(args, xr, yr, xh, yh, seed=args.seed + 1000 * r)

        last_spec = _policy_spec(net, features, stats, args.chunk)
        for execute_steps, m in args.executions:

            def last_policy(rig, net=net, stats=stats):
                return PrivilegedPolicy(rig, net, features, stats, args.chunk)

            base = folder if r == 0 and not args.dagger_rounds else folder / f"round{r}"
            suffix = f"_ens{m:g}" if m is not None else f"_e{execute_steps}"
            report_dir = base if len(args.executions) == 1 else base.with_name(base.name + suffix)
            report = evaluate(
                last_policy, report_dir,
                EvalConfig(task=args.task, trials=args.trials, seed=args.eval_seed,
                           execute_steps=execute_steps, ensemble=m, video_trials=0),
            )  # fmt: skip
            summary = report.to_json()["summary"]
            rows.append({
                "round": r,
                "execute_steps": execute_steps,
                "ensemble": m,
                "eval_seed": args.eval_seed,
                "minutes": args.minutes,
                # when the expert took over in this run's DAgger rounds (every row of the run, round 0 too)
                "policy_seconds": list(args.policy_seconds) if args.dagger_rounds else None,
                "corrections": {"kept": 0, "recorded": 0} | counts,
                "inputs": sorted(features.inputs),
                "train_steps": steps,
                "frames": len(xr),
                "moving_joints": len(stats[4]),
                "fit_l1": fit,  # normalized units, every labelled frame
                "summary": {k: summary[k] for k in ("SR", "PSR", "stage_rates", "measures_mean")},
                "report": str(report_dir / "report.json"),
            })  # fmt: skip
    return rows


def make_net(n_in: int, n_out: int):
    """The MLP: 3 x 512, GELU."""
    from torch import nn

    width = 512
    return nn.Sequential(
        nn.Linear(n_in, width), nn.GELU(), nn.Linear(width, width), nn.GELU(),
        nn.Linear(width, width), nn.GELU(), nn.Linear(width, n_out),
    )  # fmt: skip


def fit_mlp(args, x, y, xh, yh, seed: int):
    """An MLP trained ``--minutes`` of optimizer steps on (x, y); returns it, its normalization, the
    steps and its L1 fit on the training frames and the held-out ones (normalized units)."""
    import torch

    torch.manual_seed(seed)
    moving = np.flatnonzero(np.abs(y).max(axis=(0, 1)) > 1e-4)
    x_mean, x_std = x.mean(0), x.std(0) + 1e-3
    y_mean, y_std = y[:, :, moving].mean(0), y[:, :, moving].std(0) + 1e-3

    def norm_x(v):
        return torch.from_numpy((v - x_mean) / x_std)

    def norm_y(v):
        return torch.from_numpy(((v[:, :, moving] - y_mean) / y_std).reshape(len(v), -1))

    xt, yt, xht, yht = norm_x(x), norm_y(y), norm_x(xh), norm_y(yh)
    net = make_net(x.shape[1], yt.shape[1])
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    budget, steps, t0 = 60 * args.minutes, 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < budget:
        for g in opt.param_groups:  # linear decay over the wall clock
            g["lr"] = 1e-3 * max(0.02, 1 - elapsed / budget)
        i = torch.randint(0, len(xt), (args.batch,))
        loss = (net(xt[i]) - yt[i]).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        steps += 1
    net.eval()
    with torch.no_grad():
        fit = {"train": float((net(xt) - yt).abs().mean()), "heldout": float((net(xht) - yht).abs().mean())}
    return net, (x_mean, x_std, y_mean, y_std, moving), steps, fit


def record_corrections(args, r: int, policy: tuple, folder: Path) -> tuple[Path | None, dict]:
    """Round ``r``'s takeovers by the MLP ``policy`` (``_policy_spec``) into ``folder``, over ``--jobs``
    processes on consecutive seed ranges; the corrections to train on hard-linked into ``folder/kept``
    (None when there are none). Kept: the task ended in success, the expert did not give up, and the
    policy had not already finished the task before the takeover (the expert then reaches for a cup
    already stacked, which corrects nothing). Returns it and the counts."""
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    from teleop.experts import Disturbances
    from workflows.takeover import TakeoverConfig

    seed0, n, jobs = args.takeover_seed + 1000 * r, args.takeovers, max(1, min(args.jobs, args.takeovers))
    bounds = [round(n * j / jobs) for j in range(jobs + 1)]
    configs = [
        TakeoverConfig(
            task=args.task,
            episodes=bounds[j + 1] - bounds[j],
            seed=seed0 + bounds[j],
            policy_seconds=tuple(args.policy_seconds),
            execute_steps=args.executions[0][0],  # the takeovers roll out the first execution
            ensemble=args.executions[0][1],
            image_size=args.takeover_image_size,
            disturbances=Disturbances.human(),
        )
        for j in range(jobs)
    ]
    spawn = multiprocessing.get_context("spawn")  # a fresh interpreter: no forked torch threads
    with ProcessPoolExecutor(max_workers=jobs, mp_context=spawn) as pool:
        parts = [pool.submit(_record_part, policy, folder / "recorded" / f"part{j}", c)
                 for j, c in enumerate(configs)]  # fmt: skip
        results = [(j, res) for j, f in enumerate(parts) for res in f.result()]
    kept = folder / "kept"
    kept.mkdir(parents=True, exist_ok=True)
    counts = {"recorded": len(results), "success": 0, "done_before_takeover": 0, "gave_up": 0, "kept": 0}
    for j, res in results:
        gave_up = any(note.startswith("gave up") for note in res.notes)
        counts["success"] += res.success
        counts["done_before_takeover"] += res.done_before_takeover
        counts["gave_up"] += gave_up
        if res.success and not gave_up and not res.done_before_takeover:
            os.link(res.path, kept / f"episode_p{j}_{res.path.name.removeprefix('episode_')}")
            counts["kept"] += 1
    print(f"[privileged] round {r}: {counts}", flush=True)
    return (kept if counts["kept"] else None), counts


def _policy_spec(net, features: Features, stats, chunk: int) -> tuple:
    """What a recording process needs to rebuild the MLP policy (picklable)."""
    first, last = net[0], net[-1]
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    return sorted(features.inputs), (first.in_features, last.out_features), state, stats, chunk


def _record_part(policy: tuple, folder: Path, config) -> list:
    """One process's takeovers (``workflows.takeover.record_takeovers``) with the MLP driving."""
    import torch

    from workflows.takeover import record_takeovers

    torch.set_num_threads(1)
    inputs, (n_in, n_out), state, stats, chunk = policy
    net = make_net(n_in, n_out)
    net.load_state_dict(state)
    net.eval()
    features = Features(frozenset(inputs))
    return record_takeovers(lambda rig: PrivilegedPolicy(rig, net, features, stats, chunk), folder, config)


class PrivilegedPolicy(EvalPolicy):
    """The MLP behind the evaluator's interface; it reads the objects from the rig it is rolled out on."""

    name = "privileged_mlp"
    needs_images = False

    def __init__(self, rig, net, features: Features, stats, chunk: int):
        self.rig, self.net, self.features, self.chunk = rig, net, features, chunk
        self.x_mean, self.x_std, self.y_mean, self.y_std, self.moving = stats

    def reset(self, seed: int, instruction: str) -> None:
        pass

    def act(self, observation) -> np.ndarray:
        import torch

        poses = self.rig.object_poses()
        objects = np.concatenate([poses["cup_red"][:3], poses["cup_blue"][:3]])[None]
        target = observation.q if observation.target is None else observation.target
        x = self.features(observation.q[None], observation.qd[None], objects, target[None])
        with torch.no_grad():
            out = self.net(torch.from_numpy((x - self.x_mean) / self.x_std))[0].numpy()
        delta = out.reshape(self.chunk, -1) * self.y_std + self.y_mean  # (K, M)
        chunk = np.repeat(observation.q[None], self.chunk, axis=0)
        chunk[:, self.moving] += delta
        return chunk


def _after(row: dict) -> str:
    """The takeover range of a row's DAgger run ("-": no DAgger; "4-16" for rows written without it)."""
    after = row.get("policy_seconds")
    if after is None:
        return "4-16" if row.get("corrections", {}).get("recorded") else "-"
    return f"{after[0]:g}-{after[1]:g}"


def _ensemble(row: dict) -> str:
    """The row's temporal-ensemble weight ("-": chunks executed as they come)."""
    m = row.get("ensemble")
    return "-" if m is None else f"{m:g}"


def format_results(args, doc: dict) -> str:
    m = doc["machine"]
    rows = doc["rows"]
    stages = list(rows[0]["summary"]["stage_rates"]) if rows else []
    lines = [
        f"# A policy given the objects' true positions, on `{args.task}` (simulation)",
        "",
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, no GPU; torch {m.get('torch')}.",
        *(f"Command {i + 1}: `{c}`" for i, c in enumerate(doc["commands"])),
        "Data: each row's training folder, and the labelled frames it trained on (corrections included); "
        "held-out loss on "
        f"`{args.heldout}`. Each "
        "variant and seed (the torch seed of its initialization and batches): an MLP (3 x 512, GELU) "
        f"trained for its minutes at batch {args.batch} (L1 on the "
        f"normalized {args.chunk}-step chunk of deltas to q), then {args.trials} trials on the row's seeds, "
        "the cups' positions read from the simulator at every call. DAgger rounds: "
        "HG-DAgger corrections (the last round's MLP drives, the scripted expert with human-like "
        "disturbances takes over and finishes; those that succeeded, where the expert did not give up and "
        "the policy had not already finished, join the training frames), then a new "
        "MLP from scratch for the same minutes (round r with torch seed S + 1000 r).",
        "",
        "| command | inputs | training folder | frames | seed | train min | actions per chunk | ensemble m | "
        "trial seeds | "
        "takeover after (s) | DAgger round | corrections (kept / recorded) | "
        "train steps | fit train (L1) | fit held-out (L1) | SR | PSR | "
        + " | ".join(f"P{i + 1} {s}" for i, s in enumerate(stages))
        + " | closest offset (cm) | red cup highest (cm) |",
        "|" + "---|" * (19 + len(stages)),
    ]
    for r in rows:
        s, meas = r["summary"], r["summary"]["measures_mean"]
        off, lift = meas.get("cup_offset_m_min"), meas.get("red_lift_m_max")
        c = r.get("corrections", {"kept": 0, "recorded": 0})
        lines.append(
            f"| {doc['commands'].index(r['command']) + 1} | {r['variant']} + objects | "
            f"`{r.get('data') or doc.get('data', '?')}` | {r['frames']} | "
            f"{r['seed']} | "
            f"{r.get('minutes', 3.0):g} | {r.get('execute_steps', 8)} | {_ensemble(r)} | "
            f"{r.get('eval_seed', 20000)}.. | {_after(r)} | "
            f"{r.get('round', 0)} | "
            f"{c['kept']} / {c['recorded']} | "
            f"{r['train_steps']} | {r['fit_l1']['train']:.3f} | "
            f"{r['fit_l1']['heldout']:.3f} | {100 * s['SR']:.1f}% | {100 * s['PSR']:.1f}% | "
            + " | ".join(f"{100 * v:.0f}%" for v in s["stage_rates"].values())
            + f" | {'-' if off is None else f'{100 * off:.1f}'} | "
            + f"{'-' if lift is None else f'{100 * lift:.1f}'} |"
        )
    lines += [
        "",
        "Fit: mean L1 over every labelled frame, in units of each chunk element's std (holding still is "
        "not comparable across inputs and is left out). Closest offset: the trials' mean closest horizontal "
        "offset between the cups' axes (P2 needs 1.5 cm); red cup highest: the mean greatest lift of its "
        "lowest point.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
