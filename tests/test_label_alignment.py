"""Frame t of an episode pairs the observation measured at tick t with the command issued after it.

Recorded through the real path (scripted operator -> retargeter -> TeleopLoop -> SimRig -> recorder),
with the rig's calls logged in order; version-1 files (command, step, then observe) are read with the
one-frame shift applied, and the file itself is left as it was.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from recorder import schema
from recorder.dataset import EpisodeDataset, WindowConfig
from recorder.episode_file import inspect_episode, load_episode
from robots.sim_rig import SimRig
from teleop.recording import record_episodes
from teleop.replay import replay_episode
from teleop.sources import ScriptedOperator
from teleop.synthetic_operator import operator_motion


class CallLog(SimRig):
    """The real simulated rig, logging every observe/command in the order the loop makes them."""

    def __init__(self, *a, **kw):
        self.calls: list[tuple[str, np.ndarray]] = []
        super().__init__(*a, **kw)

    def observe(self, *a, **kw):
        obs = super().observe(*a, **kw)
        self.calls.append(("observe", obs.q.copy()))
        return obs

    def command(self, targets):
        self.calls.append(("command", np.array(targets, dtype=float)))
        return super().command(targets)


def _source(_i: int) -> ScriptedOperator:
    return ScriptedOperator(lambda s, t: operator_motion(s, t)[0], lambda s, t: operator_motion(s, t)[1])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("aligned")
    with CallLog(render=True, image_size=(32, 32)) as rig:
        kept = record_episodes(rig, _source, out, episodes=1, seconds=1.0, log=lambda _: None)
        calls = list(rig.calls)
    return kept[0].path, calls


def test_action_t_is_the_command_sent_after_state_t_was_measured(recorded):
    path, calls = recorded
    ep = load_episode(path, images=False)
    assert ep["schema_version"] == schema.SCHEMA_VERSION == 2 and ep["label_shift"] == 0
    n = len(ep["state"])
    assert n == 30
    # the command that followed each observation (the loop's first observe is the retargeter's reset)
    followed = [
        (q, calls[i + 1][1])
        for i, (kind, q) in enumerate(calls[:-1])
        if kind == "observe" and calls[i + 1][0] == "command"
    ]
    assert len(followed) == n
    moving = 0
    for t in range(n):
        q, sent = followed[t]
        np.testing.assert_array_equal(ep["state"][t], q)  # frame t's state is that observation
        np.testing.assert_array_equal(ep["action"][t], sent)  # and its action the command after it
        moving += int(np.abs(ep["state"][t] - (ep["state"][t + 1] if t + 1 < n else q)).max() > 1e-6)
    assert moving > n // 2  # the operator moved the rig, so a one-frame offset could not pass unseen
    # consecutive commands differ, so the old pairing (the command sent *before* the observation)
    # would have failed the checks above
    assert not np.allclose(ep["action"][1:], ep["action"][:-1])
    assert "schema v2" in inspect_episode(path).format()


def test_replay_of_aligned_frames_follows_the_states(recorded):
    path, _ = recorded
    rep = replay_episode(path)
    assert rep.frames == 30
    assert rep.arm_error_max_rad < 1e-9 and rep.hand_error_max_rad < 1e-9  # the same simulation, exactly


def _as_version_1(src, dst) -> None:
    """A copy of ``src`` stored as version 1 did: frame k's observation taken after command k."""
    with h5py.File(src, "r") as f, h5py.File(dst, "w") as g:
        for k, v in f.attrs.items():
            g.attrs[k] = v
        g.attrs["schema_version"] = 1
        for group in f:
            f.copy(f[group], g, name=group)
        # v1 frame k = (observation after command k, command k): drop the first observation and the
        # last command of the aligned file, so v1's frame k holds obs k+1 and command k
        n = f["frames/t_ns"].shape[0]
        for name in schema.frame_dataset_names(f["frames"]):
            data = f[f"frames/{name}"][:]
            del g[f"frames/{name}"]
            g.create_dataset(f"frames/{name}", data=data[:-1] if name == "action" else data[1:])
        for cam in f["cameras"]:
            end = f[f"cameras/{cam}/end"][:]
            jpeg = f[f"cameras/{cam}/jpeg"][:]
            first = int(end[0])
            del g[f"cameras/{cam}/end"], g[f"cameras/{cam}/jpeg"]
            g.create_dataset(f"cameras/{cam}/end", data=end[1:n] - first)
            g.create_dataset(f"cameras/{cam}/jpeg", data=jpeg[first:])


def test_version_1_files_are_read_with_the_shift_and_left_unchanged(recorded, tmp_path):
    path, _ = recorded
    old = tmp_path / "v1" / "episode_000000.h5"
    old.parent.mkdir()
    _as_version_1(path, old)
    before = old.read_bytes()
    s = inspect_episode(old)
    assert s.schema_version == 1 and "schema v1 (labels read one frame on" in s.format()
    new, v1 = load_episode(path, images=True), load_episode(old, images=True)
    assert v1["label_shift"] == 1 and len(v1["state"]) == len(new["state"]) - 2
    # aligned v1 frame t = the v2 frame t + 1 (v1 never saw the first observation nor sent after the last)
    np.testing.assert_array_equal(v1["state"], new["state"][1:-1])
    np.testing.assert_array_equal(v1["action"], new["action"][1:-1])
    for cam, imgs in v1["images"].items():
        np.testing.assert_array_equal(imgs, new["images"][cam][1:-1])
    raw = load_episode(old, images=False, aligned=False)
    assert raw["label_shift"] == 0 and len(raw["action"]) == len(new["action"]) - 1
    ds = EpisodeDataset(old.parent, WindowConfig(chunk=4, future_offsets=(2,)))
    item = ds.arrays(3)
    np.testing.assert_array_equal(item["state"], new["state"][4])
    np.testing.assert_array_equal(item["action"], new["action"][4:8])
    assert old.read_bytes() == before  # reading never rewrites a file
    rep = replay_episode(old)  # a v1 replay compares each state with the one after its command
    assert rep.arm_error_max_rad < 1e-9


def test_unknown_schema_version_is_named(recorded, tmp_path):
    from recorder.errors import EpisodeFormatError

    path, _ = recorded
    bad = tmp_path / "episode_000000.h5"
    bad.write_bytes(path.read_bytes())
    with h5py.File(bad, "r+") as f:
        f.attrs["schema_version"] = 7
    with pytest.raises(EpisodeFormatError, match="schema_version 7"):
        inspect_episode(bad)


def test_dart_noise_is_sent_recorded_and_kept_out_of_the_label(tmp_path):
    from teleop.command_noise import CommandNoise

    noise = CommandNoise(arm_rad=0.02, tau_s=0.3)
    with CallLog(render=True, image_size=(32, 32)) as rig:
        kept = record_episodes(
            rig, _source, tmp_path, episodes=1, seconds=1.0, log=lambda _: None, command_noise=noise
        )
        calls = list(rig.calls)
    ep = load_episode(kept[0].path, images=False)
    sent = [
        c for i, (kind, c) in enumerate(calls[1:], 1) if kind == "command" and calls[i - 1][0] == "observe"
    ]
    assert len(sent) == len(ep["action"]) == 30
    noise_rec = ep[schema.COMMAND_NOISE]
    np.testing.assert_allclose(np.array(sent), ep["action"] + noise_rec, rtol=0, atol=1e-12)
    assert np.abs(noise_rec[:, 12:]).max() == 0 and 0.005 < noise_rec[:, :12].std() < 0.05  # arms only
    # correlated over ticks (an Ornstein-Uhlenbeck process, lag-1 correlation exp(-1/9) = 0.9 at
    # 30 fps, not white jitter), pooled over the arm joints
    arm = noise_rec[:, :12]
    assert np.corrcoef(arm[:-1].ravel(), arm[1:].ravel())[0, 1] > 0.6
    assert json.loads(ep["attrs"][schema.COMMAND_NOISE])["arm_rad"] == 0.02
    rep = replay_episode(kept[0].path)  # the replay sends label + noise and follows the states exactly
    assert rep.arm_error_max_rad < 1e-9
    # the label is the demonstrator's command, not what was sent: a replay of the labels alone differs
    with SimRig(render=False) as plain:
        plain.reset(int(ep["attrs"]["seed"]))
        for a in ep["action"][:20]:
            plain.command(a)
            plain.step()
        assert np.abs(plain.observe().q[:12] - ep["state"][20, :12]).max() > 1e-3


def test_the_recorder_refuses_frames_without_their_declared_noise(tmp_path):
    from recorder.episode_writer import EpisodeMeta, EpisodeWriter
    from recorder.errors import RecorderError

    meta = EpisodeMeta(
        task="none", instruction="", fps=30.0, camera_names=(), command_noise={"arm_rad": 0.01}
    )
    with SimRig(render=False) as rig:
        obs = rig.observe()
    w = EpisodeWriter(tmp_path, meta)
    try:
        with pytest.raises(RecorderError, match="command_noise"):
            w.add_frame(obs, np.zeros(56))
        with pytest.raises(RecorderError, match="56 finite"):
            w.add_frame(obs, np.zeros(56), command_noise=np.full(56, np.nan))
    finally:
        w.discard()
