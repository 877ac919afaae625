"""The dashboard's parts without a browser: the handoff, the posed rig, panels fed by real sessions."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dashboard.config import DashboardConfig, exposure_warning
from dashboard.joint_plot import JointHistory
from dashboard.latest_value import LatestValue
from dashboard.operator_view import glove_skeleton
from dashboard.recording_panel import DashboardControl
from dashboard.rig_scene import RigKinematics
from robots.layout import JOINT_NAMES, joint_limits
from teleop.session_control import Command

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_latest_value_keeps_only_the_newest_and_counts_what_was_skipped():
    slot: LatestValue[int] = LatestValue()
    assert slot.take() == (0, None)
    for i in range(5):
        slot.publish(i)
    v, x = slot.take()
    assert (v, x) == (5, 4) and slot.overwritten == 4
    assert slot.take(v) == (v, None)  # nothing newer
    # a consumer holding no lock for long: a publisher at full speed is never held up by a slow reader
    stop = threading.Event()

    def slow_reader():
        seen = 0
        while not stop.is_set():
            seen, _ = slot.take(seen)
            time.sleep(0.01)

    t = threading.Thread(target=slow_reader)
    t.start()
    t0 = time.perf_counter()
    for i in range(20000):
        slot.publish(i)
    dt = time.perf_counter() - t0
    stop.set()
    t.join()
    assert slot.take()[1] == 19999
    assert dt < 2.0, dt  # 20k pointer swaps; a queue to a 100 Hz reader would have taken minutes


def test_config_rejects_bad_values_and_warns_when_exposed():
    assert exposure_warning(DashboardConfig()) is None
    assert "0.0.0.0" in exposure_warning(DashboardConfig(host="0.0.0.0"))
    with pytest.raises(ValueError, match="port"):
        DashboardConfig(port=70000)
    with pytest.raises(ValueError, match="scene_hz"):
        DashboardConfig(scene_hz=0)


def test_rig_is_posed_like_the_simulation(sim_rig):
    """The dashboard's own kinematics put every body where the simulation does for the same 56-vector."""
    kin = RigKinematics(sim_rig.config.description, sim_rig.config.task)
    lim = joint_limits()
    rng = np.random.default_rng(3)
    q = lim.lower + rng.uniform(0.2, 0.8, 56) * (lim.upper - lim.lower)
    sim_rig.reset(0)
    sim_rig.set_joint_positions(q)
    kin.pose(q)
    for body in ("left_wrist_3_link", "right_hand_wrist", "right_index_DP", "left_thumb_DP"):
        p, quat = kin.body_pose(body)
        b = sim_rig.model.body(body).id
        np.testing.assert_allclose(p, sim_rig.data.xpos[b], atol=1e-9)
        assert abs(abs(np.dot(quat, sim_rig.data.xquat[b])) - 1) < 1e-9
    from robots.errors import CommandError

    with pytest.raises(CommandError):
        kin.pose(np.zeros(12))


def test_glove_skeleton_bends_with_the_angles():
    open_hand = glove_skeleton("right", np.zeros(20))
    fist = np.zeros(20)
    fist[[5, 6, 7, 9, 10, 11, 13, 14, 15, 17, 18, 19]] = 1.2  # index..pinky flexions
    closed = glove_skeleton("right", fist)
    assert open_hand.shape == closed.shape == (20, 2, 3)
    # the index tip (last index segment's end) moves towards the palm side (+x) and comes back down in z
    tip_open, tip_closed = open_hand[7, 1], closed[7, 1]  # thumb: 4 segments, index: base + 3
    assert tip_closed[0] > tip_open[0] + 0.02 and tip_closed[2] < tip_open[2] - 0.02
    assert glove_skeleton("left", np.zeros(20))[5, 1, 1] == pytest.approx(-open_hand[5, 1, 1])
    with pytest.raises(ValueError, match="20"):
        glove_skeleton("right", np.zeros(22))


def test_joint_history_is_a_ring_oldest_first():
    h = JointHistory(4)
    for i in range(6):
        h.push(float(i), np.full(56, i), None if i == 5 else np.full(56, -i))
    t, cmd, q = h.arrays()
    assert t.tolist() == [2, 3, 4, 5] and q[:, 0].tolist() == [2, 3, 4, 5]
    assert np.isnan(cmd[-1]).all() and cmd[0, 0] == -2


@pytest.fixture
def dashboard(request):
    from dashboard.server import Dashboard

    kw = getattr(request, "param", {})
    d = Dashboard(DashboardConfig(port=free_port()), log=lambda _m: None, **kw)
    yield d
    d.close()


def test_a_recording_session_feeds_the_dashboard_and_its_buttons_drive_it(tmp_path):
    """A real session on the simulated rig, controlled only by pushes a dashboard button would make."""
    from dashboard.server import Dashboard
    from retarget.profile import CalibrationProfile
    from robots.sim_rig import SimRig
    from teleop.recording import record_episodes
    from teleop.sources import ScriptedOperator
    from teleop.synthetic_operator import operator_motion

    out = tmp_path / "eps"
    control = DashboardControl(instruction="put the red cup in the blue one")
    with SimRig(image_size=(64, 64)) as rig:
        dash = Dashboard(DashboardConfig(port=free_port()), recording=(control, out), log=lambda _m: None)
        try:
            control.push(Command.START)

            def keep_when_stopped():  # what the operator does: Keep once the episode has stopped
                wait_for = time.monotonic() + 60
                while not control.recording and time.monotonic() < wait_for:
                    time.sleep(0.01)
                while control.recording and time.monotonic() < wait_for:
                    time.sleep(0.01)
                control.push(Command.KEEP)

            threading.Thread(target=keep_when_stopped, daemon=True).start()

            def make(_i):
                return ScriptedOperator(
                    lambda s, t: operator_motion(s, t)[0], lambda s, t: operator_motion(s, t)[1]
                )

            profile = CalibrationProfile.default("scripted")
            kept = record_episodes(
                rig, make, out, 1, 0.5, profile=profile, control=control, log=dash.recording.log,
                on_tick=dash.session_watcher(rig), instruction=lambda: control.instruction,
            )  # fmt: skip
            deadline = time.monotonic() + 5
            while dash.frames_drawn == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.6)  # a text refresh
            assert dash.frames_drawn > 0 and dash.rig.updates > 0
            assert "ik" in dash.diag.content and "loop" in dash.diag.content
            assert "episodes in folder: **1**" in dash.recording.status.content
            assert dash.history.n > 0
        finally:
            dash.close()
    from recorder.episode_file import inspect_episode

    assert len(kept) == 1
    summary = inspect_episode(kept[0].path)
    assert summary.frames == 15 and summary.instruction == "put the red cup in the blue one"


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    from conftest import record_episodes

    return record_episodes(tmp_path_factory.mktemp("dash_eps"), episodes=1, seconds=1.0, image_size=64)


def test_episode_browser_scrubs_the_recorded_state_into_the_scene(episodes):
    from dashboard.server import Dashboard
    from recorder.episode_file import load_episode

    d = Dashboard(DashboardConfig(port=free_port()), episodes=episodes, log=lambda _m: None)
    try:
        names = d.episodes.pick.options
        assert len(names) == 2 and names[1].startswith("episode_")
        d.episodes.pick.value = names[1]
        assert d.view.value == "episode" and d.episodes.frame_shown == 0
        ep = load_episode(episodes / names[1], images=False)
        np.testing.assert_allclose(d.rig.last_q, ep["state"][0])
        before = d.rig.kin.body_pose("right_wrist_3_link")[0]
        nodes_before = np.array([h.wxyz for h in d.rig._handles])
        last = len(ep["t_ns"]) - 1
        d.episodes.slider.value = last
        assert d.episodes.frame_shown == last
        np.testing.assert_allclose(d.rig.last_q, ep["state"][last])
        assert np.linalg.norm(d.rig.kin.body_pose("right_wrist_3_link")[0] - before) > 1e-3
        assert np.abs(np.array([h.wxyz for h in d.rig._handles]) - nodes_before).max() > 1e-3  # sent
        # the simulated episode recorded its objects: they are shown where they were
        assert ep["object_names"] and ep["object_poses"].shape == (
            len(ep["t_ns"]),
            len(ep["object_names"]),
            7,
        )
        for k, name in enumerate(ep["object_names"]):
            assert d.rig.frames[name].visible is not False
            np.testing.assert_allclose(
                d.rig.kin.body_pose(name)[0], ep["object_poses"][last, k, :3], atol=1e-9
            )
        # playback at 8x runs to the end
        d.episodes.slider.value = 0
        d.episodes.speed.value = "8x"
        d.episodes._toggle()
        for _ in range(50):
            d.episodes.advance(0.05)
        assert d.episodes.frame_shown == last and not d.episodes.playing
    finally:
        d.close()


def test_joint_names_cover_the_limb_picker():
    from dashboard.joint_plot import LIMBS

    assert sum(len(JOINT_NAMES[s]) for s in LIMBS.values()) == 56


def test_lima_dashboard_cli_rejects_a_bad_port_and_warns_when_exposed(tmp_path):
    r = subprocess.run([str(BIN / "lima"), "dashboard", "--port", "99999"], capture_output=True, text=True)
    assert r.returncode == 2 and "port" in r.stderr
    port = free_port()
    p = subprocess.Popen(
        [str(BIN / "lima"), "dashboard", "--host", "0.0.0.0", "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        lines = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            lines.append(line)
            if "[dashboard] open" in line:
                break
        text = "".join(lines)
        assert "warning: the dashboard binds 0.0.0.0" in text and f":{port}" in text
    finally:
        p.terminate()
        p.wait(timeout=20)


def test_rollout_panel_runs_a_policy_on_the_sim_rig_and_replays_it(episodes_64, tmp_path):
    """A tiny checkpoint (2 training steps: the panel is under test, not the policy's skill)."""
    from dashboard.server import Dashboard
    from lima.configuration_lima import preset
    from lima.trainer import TrainConfig, train

    cfg = preset("tiny", image_size=64, patch=2, chunk=16, coarse_steps=4, intent_lag=8)
    tc = TrainConfig(steps=2, batch_size=2, warmup_steps=1, decay_steps=2, num_workers=0, log_every=1,
                     checkpoint_every=100, tokenizer_steps=2)  # fmt: skip
    run = train(episodes_64, tmp_path / "run", cfg, tc, progress=False)
    d = Dashboard(DashboardConfig(port=free_port()), policy=run, log=lambda _m: None)
    try:
        p = d.rollouts
        p.seconds.value = 0.3  # 9 control steps at 30 fps
        p.launch()
        p.job.result(timeout=120)
        assert p.error is None, p.error
        trace = p.runner.trace
        assert len(trace) == 9
        assert all(s.chunk.shape == (16, 56) and np.isfinite(s.chunk).all() for s in trace)
        # the Dreamer refreshed every delta_t = 4 steps; its imagined views were decoded for each intent
        assert p.runner.policy.runtime.stats.dreamer_started_at == [0, 4, 8]
        assert {s.intent_step for s in trace} <= {0, 4, 8} and trace[0].intent_step == 0
        for s in trace:
            assert set(s.imagined) == {"head", "left_wrist", "right_wrist"}
            assert all(img.shape == (64, 64, 3) and img.dtype == np.uint8 for img in s.imagined.values())
            assert s.act_ms > 0 and s.refiner_ms > 0
        # commands sent are the chunks' first actions, within the joint limits
        lim = joint_limits()
        for s in trace:
            assert lim.contains(s.command, tol=1e-9)
        p.refresh()
        assert "act" in p.status.content and "Dreamer" in p.status.content
        # replay: the scrubber poses the scene from the stored step
        p.replay.value = 5
        assert d.view.value == "rollout replay"
        np.testing.assert_allclose(d.rig.last_q, trace[5].q)
        assert p.chart.data[1].shape == (16,)
    finally:
        d.close()


class _RecordingServer:
    """Stands in for viser's server in the scene view: records every node property set."""

    def __init__(self):
        self.sent: list[tuple[str, str]] = []
        self.scene = self

    def add_frame(self, name, show_axes=False):
        server = self

        class Node:
            def __setattr__(self, key, value):
                server.sent.append((name, key))
                object.__setattr__(self, key, value)

        return Node()

    def add_mesh_simple(self, *args, **kwargs):
        return None

    def atomic(self):
        import contextlib

        return contextlib.nullcontext()


def test_scene_nodes_nest_like_the_body_tree_and_only_moving_joints_are_sent():
    from dashboard.rig_scene import RigSceneView
    from robots.rig_description import home_configuration
    from robots.rotations import quat_to_matrix

    kin = RigKinematics(task=None)
    server = _RecordingServer()
    view = RigSceneView(server, kin)  # type: ignore[arg-type]
    q = home_configuration()
    view.show(q)
    # the local poses composed down the tree give back every body's world pose
    local, m, d = view.local_poses(), kin.model, kin.data
    T = {0: np.eye(4)}
    for i, b in enumerate(view._ids):
        L = np.eye(4)
        L[:3, :3], L[:3, 3] = quat_to_matrix(local[i, 3:]), local[i, :3]
        T[b] = T[int(m.body_parentid[b])] @ L
        np.testing.assert_allclose(T[b][:3, 3], d.xpos[b], atol=1e-9)
        np.testing.assert_allclose(T[b][:3, :3], d.xmat[b].reshape(3, 3), atol=1e-9)
    server.sent.clear()
    q2 = q.copy()
    q2[JOINT_NAMES.index("left_shoulder_pan")] += 0.2  # one arm joint: the whole arm moves in the world
    q2[JOINT_NAMES.index("right_index_MCP_FE")] += 0.3
    view.show(q2)
    assert len(server.sent) == 2 and {k for _, k in server.sent} == {"wxyz"}
    assert view.show(q2) == 0  # nothing changed: nothing sent


def test_rate_governor_backs_off_while_the_loop_is_slow_and_recovers():
    from dashboard.rate_governor import RateGovernor

    g = RateGovernor(nominal_hz=30.0)
    t = 0.0
    for _ in range(4):
        t += 0.6
        g.update(20.0, t)
    assert g.scale == pytest.approx(0.6**4) and g.backoffs == 4
    g.update(20.0, t + 0.1)  # within the interval: no change
    assert g.scale == pytest.approx(0.6**4)
    for _ in range(40):
        t += 0.6
        g.update(float("nan"), t)  # no loop: unchanged
        g.update(30.0, t + 0.3)
    assert g.scale == 1.0
    for _ in range(30):
        t += 0.6
        g.update(1.0, t)
    assert g.scale == g.min_scale
    with pytest.raises(ValueError, match="nominal_hz"):
        RateGovernor(nominal_hz=0)
