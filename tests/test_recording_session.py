"""A recording session driven by operator commands: discard, re-record, keep, quit."""

from __future__ import annotations

import numpy as np

from recorder.episode_file import inspect_episode
from robots.sim_rig import SimRig
from teleop.recording import record_episodes
from teleop.session_control import Command, QueueControl
from teleop.sources import ScriptedOperator
from teleop.synthetic_operator import operator_motion


class ScriptedControl(QueueControl):
    """Decisions in order; a 'stop' arrives after a given number of recorded ticks."""

    def __init__(self, decisions: list[Command], stop_after: list[int]):
        super().__init__()
        self.decisions, self.stop_after, self.ticks = list(decisions), list(stop_after), 0

    def poll(self) -> Command | None:
        if not self.recording:
            return None
        self.ticks += 1
        if self.stop_after and self.ticks > self.stop_after[0]:
            self.stop_after.pop(0)
            self.ticks = 0
            return Command.STOP
        return None

    def wait(self, timeout: float | None = None) -> Command | None:
        return self.decisions.pop(0) if self.decisions else Command.QUIT


def _source(_i: int) -> ScriptedOperator:
    return ScriptedOperator(lambda s, t: operator_motion(s, t)[0], lambda s, t: operator_motion(s, t)[1])


def test_discard_rerecord_keep_quit(tmp_path):
    control = ScriptedControl(
        [
            Command.START,
            Command.DISCARD,
            Command.START,
            Command.RERECORD,
            Command.KEEP,
            Command.START,
            Command.QUIT,
        ],
        stop_after=[10, 12, 8, 5],
    )
    logs: list[str] = []
    with SimRig(render=True, image_size=(48, 48)) as rig:
        kept = record_episodes(
            rig, _source, tmp_path, episodes=3, seconds=5.0, control=control, log=logs.append
        )
    assert len(kept) == 1 and kept[0].frames == 8  # the re-recorded take
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == ["episode_000000.h5"]  # discarded takes leave nothing behind
    s = inspect_episode(files[0])
    assert s.frames == 8 and s.status == "complete"
    assert any("discarded" in line for line in logs) and any("rerecord" in line for line in logs)


def test_auto_control_records_full_episodes(tmp_path):
    with SimRig(render=True, image_size=(48, 48)) as rig:
        kept = record_episodes(rig, _source, tmp_path, episodes=2, seconds=0.5, log=lambda _: None)
    assert [k.frames for k in kept] == [15, 15]
    assert np.all([k.dropped_frames == 0 for k in kept])
    from recorder.episode_file import load_episode

    ep = load_episode(kept[0].path, images=False)  # the task's objects, frame by frame
    assert ep["object_names"] and ep["object_poses"].shape == (15, len(ep["object_names"]), 7)
    assert np.all(np.isfinite(ep["object_poses"]))
