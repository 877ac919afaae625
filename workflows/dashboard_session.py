"""Wiring: a recording session driven and watched from the dashboard (``lima-teleop record --dashboard``)
and the stand-alone dashboard (``lima dashboard``)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from dashboard.config import DashboardConfig
from dashboard.recording_panel import DashboardControl
from dashboard.server import Dashboard
from recorder.episode_writer import RecorderConfig
from retarget.profile import CalibrationProfile
from robots.rig import Rig
from teleop.recording import EpisodeResult, record_episodes
from teleop.sources import OperatorSource


def record_with_dashboard(
    rig: Rig,
    make_source: Callable[[int], OperatorSource],
    out: str | Path,
    episodes: int,
    seconds: float,
    *,
    config: DashboardConfig | None = None,
    profile: CalibrationProfile | None = None,
    operator: str = "scripted",
    recorder: RecorderConfig | None = None,
    seed: int = 0,
    policy: Path | None = None,
    retarget_on: str = "tick",
    task: str | None = None,
) -> list[EpisodeResult]:
    """Record on the host clock with the dashboard's buttons as the session control. ``task``: what
    is recorded on a rig that sets up no task itself (hardware)."""
    out = Path(out)
    profile = profile or CalibrationProfile.default(operator)
    control = DashboardControl(instruction=rig.task_instruction)
    dash = Dashboard(
        config, description=rig.description, task=rig.task_name, episodes=out, policy=policy,
        recording=(control, out), R_rig_tracking=profile.R_rig_tracking,
    )  # fmt: skip
    assert dash.recording is not None
    try:
        return record_episodes(
            rig, make_source, out, episodes, seconds, profile=profile, operator=operator, realtime=True,
            retarget_on=retarget_on,
            recorder=recorder, seed=seed, control=control, log=dash.recording.log,
            on_tick=dash.session_watcher(rig), instruction=lambda: control.instruction, task=task,
        )  # fmt: skip
    finally:
        dash.close()


def serve(
    config: DashboardConfig | None = None,
    *,
    episodes: Path | None = None,
    policy: Path | None = None,
    task: str = "stack_cup",
    seconds: float | None = None,
) -> Dashboard:
    """Run the dashboard until Ctrl-C (or for ``seconds``); returns it closed."""
    dash = Dashboard(config, task=task, episodes=episodes, policy=policy)
    try:
        t_end = None if seconds is None else time.monotonic() + seconds
        while t_end is None or time.monotonic() < t_end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        dash.close()
    return dash
