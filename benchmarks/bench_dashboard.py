"""A 30 fps recording loop with the dashboard open in two headless Chromium tabs, against the same loop
without a dashboard, in one run on one machine.

    .venv/bin/python -m benchmarks.bench_dashboard [--seconds 20] [--image-size 224]

The loop is ``lima-teleop record``'s: ``teleop.recording.record_episodes`` on the simulated rig (three
cameras rendered every tick), the scripted operator, the retargeter and the episode writer, paced on
the host clock. With the dashboard, every tick is handed to it (``Dashboard.session_watcher``) and two
tabs of Debian's chromium (software WebGL, on the same CPUs) draw the rig, cameras and plots. Reported
per condition: achieved loop rate, late ticks (started more than half a period late), the interval
between consecutive ticks (median, p99, max), and the time the hand-over costs the loop per tick.

Each condition runs twice: with the loop at the default priority, and with the loop thread at nice
-10 (``lima-teleop record --loop-nice -10``; needs CAP_SYS_NICE). The browsers and the dashboard's
own threads run at the default priority.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from workflows.machine import describe

NICES = (0, -10)  # the loop thread's niceness: default, and ahead of the browsers
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _session(seconds: float, image_size: int, out: Path, watcher_factory=None, loop_nice: int = 0) -> dict:
    from robots.sim_rig import SimRig, SimRigConfig
    from teleop.recording import record_episodes
    from teleop.session_control import AutoControl
    from teleop.sources import ScriptedOperator
    from teleop.synthetic_operator import operator_motion

    def make(_i):
        return ScriptedOperator(lambda s, t: operator_motion(s, t)[0], lambda s, t: operator_motion(s, t)[1])

    from teleop.thread_priority import loop_priority

    ticks: list[float] = []
    handover: list[float] = []
    with (
        loop_priority(loop_nice) as msg,  # this thread, the renderer's threads, the session's group
        SimRig(SimRigConfig(image_size=(image_size, image_size))) as rig,
    ):
        if "could not" in msg:
            raise SystemExit(msg)
        watcher = watcher_factory(rig) if watcher_factory else None

        def on_tick(tick) -> None:
            ticks.append(time.perf_counter())
            if watcher is not None:
                t0 = time.perf_counter()
                watcher(tick)
                handover.append(time.perf_counter() - t0)

        res = record_episodes(
            rig, make, out, 1, seconds, realtime=True, control=AutoControl(), on_tick=on_tick,
            log=lambda _m: None,
        )[0]  # fmt: skip
    dt = np.diff(ticks) * 1e3
    return {
        "loop_nice": loop_nice,
        "load_average_1min_after": os.getloadavg()[0],  # other work on the machine competes for the CPUs
        "ticks": res.frames,
        "achieved_fps": res.achieved_fps,
        "interval_ms": {
            "median": float(np.median(dt)),
            "p99": float(np.percentile(dt, 99)),
            "max": float(dt.max()),
        },
        "ticks_over_1.5_periods": int(np.sum(dt > 1.5e3 / 30)),
        "dropped_frames": res.dropped_frames,
        "handover_ms": {
            "median": float(np.median(handover) * 1e3),
            "p99": float(np.percentile(handover, 99) * 1e3),
        }
        if handover
        else None,
    }


def run(seconds: float, image_size: int, out: Path) -> dict:
    from playwright.sync_api import sync_playwright

    from dashboard.config import DashboardConfig
    from dashboard.server import Dashboard

    tmp = Path(tempfile.mkdtemp(prefix="bench_dashboard_"))
    exe = shutil.which("chromium") or "/usr/bin/chromium"
    try:
        results: dict = {"seconds": seconds, "image_size": image_size, "fps": 30.0}
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)  # at the default priority
            dash = Dashboard(DashboardConfig(port=_free_port()), log=lambda _m: None)
            try:
                for nice in NICES:
                    results[f"without_dashboard_nice{nice}"] = _session(
                        seconds, image_size, tmp / f"plain{nice}", None, nice
                    )
                    pages = []
                    for _ in range(2):
                        page = browser.new_page(viewport={"width": 1280, "height": 800})
                        page.goto(dash.url)
                        page.wait_for_selector("canvas", timeout=60_000)
                        pages.append(page)
                    deadline = time.monotonic() + 30
                    while len(dash.server.get_clients()) < 2 and time.monotonic() < deadline:
                        time.sleep(0.1)
                    results["tabs"] = len(dash.server.get_clients())
                    time.sleep(2.0)  # the tabs have loaded the scene
                    drawn0, skipped0, backoffs0 = (
                        dash.frames_drawn,
                        dash.live.overwritten,
                        dash.governor.backoffs,
                    )
                    r = _session(seconds, image_size, tmp / f"dash{nice}", dash.session_watcher, nice)
                    r["dashboard_frames_drawn"] = dash.frames_drawn - drawn0
                    r["dashboard_samples_skipped"] = dash.live.overwritten - skipped0
                    r["governor_backoffs"] = dash.governor.backoffs - backoffs0
                    r["governor_scale_at_end"] = dash.governor.scale
                    results[f"with_dashboard_nice{nice}"] = r
                    pages[0].screenshot(path=str(out.with_suffix(".png")))
                    for page in pages:
                        page.close()
                    deadline = time.monotonic() + 10  # the governor recovers before the next condition
                    while dash.governor.scale < 1.0 and time.monotonic() < deadline:
                        time.sleep(0.2)
                browser.close()
            finally:
                dash.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for nice in NICES:
        a, b = results[f"without_dashboard_nice{nice}"], results[f"with_dashboard_nice{nice}"]
        results[f"ratio_fps_nice{nice}"] = b["achieved_fps"] / a["achieved_fps"]
        results[f"ratio_interval_p99_nice{nice}"] = b["interval_ms"]["p99"] / a["interval_ms"]["p99"]
    results["machine"] = describe()
    return results


def _report(r: dict, cmd: str) -> str:

    def row(name, x):
        ho = x["handover_ms"]
        return (
            f"| {name} | {x['achieved_fps']:.2f} | {x['interval_ms']['median']:.1f} "
            f"| {x['interval_ms']['p99']:.1f} "
            f"| {x['interval_ms']['max']:.1f} | {x['ticks_over_1.5_periods']} | {x['dropped_frames']} | "
            f"{'-' if ho is None else f'{ho["median"]:.2f} / {ho["p99"]:.2f}'} |"
        )

    m = r["machine"]
    conds = [(f"{w} dashboard, loop nice {n}", r[f"{k}_dashboard_nice{n}"]) for n in NICES for w, k in
             (("without", "without"), ("with", "with"))]  # fmt: skip
    load = " / ".join(f"{x['load_average_1min_after']:.1f}" for _, x in conds)
    return "\n".join(
        [
            "# Dashboard: a 30 fps recording loop with the dashboard open in two browser tabs",
            "",
            f"Command: `{cmd}`",
            "",
            f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, Python {m['python']}, {m['platform']}; "
            f"mujoco {m.get('mujoco')}, numpy {m.get('numpy')}. No GPU: MuJoCo renders with EGL on Mesa, "
            "Chromium draws WebGL with SwiftShader, on the same CPUs as the loop. 1-minute load average "
            f"after each condition (in table order): {load} (a load above the CPU count means other "
            "processes took CPU time too).",
            "",
            f"`lima-teleop record`'s loop (SimRig, three {r['image_size']}x{r['image_size']} cameras "
            "rendered every tick, scripted operator, retargeter, episode writer), paced at 30 fps for "
            f"{r['seconds']:.0f} s; "
            f"then the same with the dashboard served and {r['tabs']} headless Chromium tabs connected.",
            "",
            "| condition | loop rate (Hz) | tick interval median (ms) | p99 (ms) | max (ms) "
            "| ticks > 1.5 periods | dropped frames | hand-over to dashboard median / p99 (ms) |",
            "|---|---|---|---|---|---|---|---|",
            *(row(name.replace("with dashboard", f"dashboard, {r['tabs']} tabs"), x) for name, x in conds),
            "",
            *(
                f"- Loop nice {n}: loop rate with / without the dashboard **{r[f'ratio_fps_nice{n}']:.3f}**; "
                f"p99 tick interval ratio {r[f'ratio_interval_p99_nice{n}']:.2f}. The dashboard drew "
                f"{x['dashboard_frames_drawn']} of {x['ticks']} ticks into the scene, skipped "
                f"{x['dashboard_samples_skipped']} (latest-value hand-over: the loop never waits), and its "
                f"rate governor backed off {x['governor_backoffs']} times (update scale at the end "
                f"{x['governor_scale_at_end']:.2f})."
                for n in NICES
                for x in [r[f"with_dashboard_nice{n}"]]
            ),
            "",
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--image-size", type=int, default=224)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/dashboard.md"))
    a = ap.parse_args()
    r = run(a.seconds, a.image_size, a.out)
    cmd = (
        f".venv/bin/python -m benchmarks.bench_dashboard --seconds {a.seconds:g} --image-size {a.image_size}"
    )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(_report(r, cmd))
    a.out.with_suffix(".json").write_text(json.dumps(r, indent=2))
    print(a.out.read_text())


if __name__ == "__main__":
    main()
