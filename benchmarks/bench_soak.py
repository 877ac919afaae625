"""An hour of recording on the simulated rig: does anything grow, drop or break?

    .venv/bin/python -m benchmarks.bench_soak [--minutes 60] [--out runs/soak]

Runs ``lima-teleop record`` (three 224x224 cameras, the Stack Cup expert, real time) for ``--minutes``
through :func:`workflows.soak.run_soak`, then writes ``benchmarks/results/soak.{json,md}``: dropped
frames, RSS growth, open files and threads at the start and the end, and whether every episode
validates. Run it alone on the machine: a second job on two cores makes the recorder late.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=Path("runs/soak"))
    ap.add_argument("--results", type=Path, default=Path("benchmarks/results/soak"))
    ap.add_argument("--keep", action="store_true", help="keep the recorded episodes (GBs for an hour)")
    args = ap.parse_args()

    from workflows.machine import summary
    from workflows.soak import SoakConfig, run_soak

    if args.out.exists():
        shutil.rmtree(args.out)
    config = SoakConfig(out=args.out, minutes=args.minutes)
    report = run_soak(config)
    data = report.to_json() | {
        "machine": summary(),
        "bench_command": f"python -m benchmarks.bench_soak --minutes {args.minutes:g}",
    }
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.with_suffix(".json").write_text(json.dumps(data, indent=1))
    args.results.with_suffix(".md").write_text(_markdown(data))
    print(args.results.with_suffix(".md").read_text())
    if not args.keep:
        shutil.rmtree(args.out / "episodes", ignore_errors=True)


def _markdown(d: dict) -> str:
    s, c = d["summary"], d["config"]
    rows = [
        ("recorded", f"{s['minutes']:.1f} min, {s['episodes_kept']} episodes kept "
                     f"(mean {s['mean_episode_s']:.1f} s: the expert ends an episode when it is done)"),
        ("frames", f"{s['frames']}"),
        ("dropped frames", f"{s['dropped_frames']}"),
        ("late frames (gap > 1.5 periods)", f"{s['late_frames']}"),
        ("late ticks (started > half a period late, counted by the loop)", f"{s['late_ticks']}"),
        ("frame intervals recorded / due at the nominal rate", f"{s['real_time_fraction']:.3f}"),
        ("episodes whose file holds other than the frames the recorder logged",
         f"{s['frames_unlike_log']}"),
        ("episodes valid by `inspect`", f"{s['episodes_valid']} / {s['episodes_kept']}"),
        ("RSS, median of the first / last window", f"{s['rss_first_mb']:.1f} / {s['rss_last_mb']:.1f} MB "
                                                   f"({s['rss_growth_pct']:+.2f}%)"),
        ("open files, max of the first / last window",
         f"{s['open_files_first_max']} / {s['open_files_last_max']}"),
        ("threads, max of the first / last window", f"{s['threads_first_max']} / {s['threads_last_max']}"),
        ("writer backlog, max (frames)", f"{s['backlog_max']}"),
    ]  # fmt: skip
    rss = [(x["t_s"] / 60, x["rss_kb"] / 1024, x["open_files"]) for x in d["samples"]]
    every = max(1, len(rss) // 12)
    trace = " ".join(f"{t:.0f} min {m:.0f} MB/{f} fd;" for t, m, f in rss[::every])
    return "\n".join(
        [
            "# Recording soak (simulated rig, three cameras, real time)",
            "",
            f"Machine: {d['machine']}",
            "",
            f"Command: `{d['bench_command']}`, meant to run alone on the machine. It runs "
            f"`{' '.join(['lima-teleop', *d['command'][3:]])}` and samples the process every "
            f"{c['sample_s']:g} s; windows: {c['window_s']:g} s, the first after a {c['warmup_s']:g} s "
            "warm-up.",
            "",
            "| what | measured |",
            "|---|---|",
            *[f"| {a} | {b} |" for a, b in rows],
            "",
            f"RSS / open files over the run: {trace}",
            "",
        ]
    )


if __name__ == "__main__":
    main()
