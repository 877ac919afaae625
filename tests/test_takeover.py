"""Corrections recorded after a policy: the expert takes the simulated rig over mid-task."""

from __future__ import annotations

import json
from collections.abc import Iterator

import h5py
import numpy as np
import pytest

from recorder import schema
from recorder.dataset import EpisodeDataset
from recorder.episode_file import inspect_episode, load_episode
from recorder.errors import EpisodeFormatError
from robots.tasks.stack_cup import BASE, PICK
from teleop.experts import ExpertOperator
from teleop.experts.stack_cup import StackCupExpert
from workflows.eval_policies import ScriptedEvalPolicy
from workflows.eval_policy import EvalPolicy
from workflows.takeover import TakeoverConfig, record_takeovers


class HoldStill(EvalPolicy):
    """A policy that keeps the robot where it is (the plainest thing a policy hands over)."""

    name = "hold"
    needs_images = False

    def __init__(self, rig):
        self.rig = rig

    def reset(self, seed: int, instruction: str) -> None:
        pass

    def act(self, observation) -> np.ndarray:
        return self.rig.target[None]


@pytest.fixture(scope="module")
def held(tmp_path_factory):
    out = tmp_path_factory.mktemp("takeover_hold")
    cfg = TakeoverConfig(episodes=1, seed=3, policy_seconds=(1.0, 1.0), max_seconds=25.0, image_size=64)
    return out, record_takeovers(HoldStill, out, cfg, log=lambda _: None)


def test_the_expert_takes_over_and_the_labels_start_at_the_takeover(held):
    out, (res,) = held
    assert res.success and res.expert_finished and res.takeover_frame == 30
    assert not res.done_before_takeover
    ep = load_episode(res.path, images=False)
    attrs = ep["attrs"]
    assert attrs["operator"] == "takeover:hold" and int(attrs["seed"]) == 3
    assert int(attrs[schema.LABELS_FROM_FRAME]) == 30 and bool(attrs["success"])
    assert ep["state"].shape == (res.frames, 56)
    # the policy held still: its 30 actions are the robot's start target; the expert's then move it
    np.testing.assert_array_equal(ep["action"][:30], np.repeat(ep["action"][:1], 30, axis=0))
    assert np.abs(ep["action"][-1] - ep["action"][0]).max() > 0.1
    summary = inspect_episode(res.path)  # what lima-teleop inspect prints
    assert summary.labels_from_frame == 30 and "a correction: labels from frame 30" in summary.format()
    ds = EpisodeDataset(out)
    assert ds.index[0] == (0, 30) and len(ds) == res.frames - 30  # no item takes the policy's actions
    np.testing.assert_array_equal(ds.arrays(0)["action"][0], ep["action"][30])


def test_the_lerobot_export_starts_at_the_takeover(held, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from recorder.lerobot_export import export_lerobot

    _, (res,) = held
    out = export_lerobot([res.path], tmp_path / "lr", repo_id="local/takeover", log=lambda _: None)
    ds = LeRobotDataset("local/takeover", root=out, video_backend="pyav")
    ep = load_episode(res.path, images=False)
    assert len(ds) == res.frames - 30
    np.testing.assert_array_equal(ds[0]["action"].numpy(), ep["action"][30].astype(np.float32))
    np.testing.assert_array_equal(ds[0]["observation.state"].numpy(), ep["state"][30].astype(np.float32))


def test_a_cup_already_in_the_hand_is_carried_on_not_dropped(tmp_path):
    # the expert itself as "the policy" until 6.2 s: by then it has lifted the cup and started the carry
    cfg = TakeoverConfig(episodes=1, seed=0, policy_seconds=(6.2, 6.2), max_seconds=25.0, image_size=64)
    (res,) = record_takeovers(
        lambda rig: ScriptedEvalPolicy(rig, "stack_cup"), tmp_path, cfg, log=lambda _: None
    )
    assert "takeover: the cup is in the hand" in res.notes
    assert res.success and res.takeover_frame == 186 and not res.done_before_takeover
    with h5py.File(res.path, "r") as f:
        stages = json.loads(f.attrs["stages"])
        red_z = f[f"{schema.FRAMES}/{schema.OBJECT_POSES}"][res.takeover_frame :, 0, 2]
    assert stages == {"grasp_cup": True, "stack_cup": True}
    assert red_z.min() > 0.02  # never back on the table: held, then resting nested in the blue cup


def test_a_takeover_after_the_policy_finished_the_task_says_so(tmp_path):
    # the expert itself as "the policy" for 14 s: it has stacked the cup and let go by then, so the frames
    # the expert drives after the takeover correct nothing, and DAgger must be able to tell
    cfg = TakeoverConfig(episodes=1, seed=0, policy_seconds=(14.0, 14.0), max_seconds=20.0, image_size=64)
    lines: list[str] = []
    (res,) = record_takeovers(
        lambda rig: ScriptedEvalPolicy(rig, "stack_cup"), tmp_path, cfg, log=lines.append
    )
    assert res.done_before_takeover and res.success
    assert "the policy had already finished the task" in lines[0]
    # and the expert leaves the stack alone: reaching for a stacked cup can only knock it over
    assert res.notes == ["takeover: the cup is already stacked, the hand off it: nothing to correct"]
    assert res.frames == res.takeover_frame + 1


def test_takeover_config_and_tasks_are_checked(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="policy_seconds"):
        TakeoverConfig(policy_seconds=(5.0, 2.0))
    with pytest.raises(ValueError, match="max_seconds 8"):
        TakeoverConfig(policy_seconds=(3.0, 9.0), max_seconds=8.0)
    with pytest.raises(ValueError, match="episodes must be >= 1, got 0"):
        TakeoverConfig(episodes=0)
    from teleop.experts.make_coffee import MakeCoffeeExpert

    monkeypatch.setattr(MakeCoffeeExpert, "supports_takeover", False)  # an expert that cannot
    with pytest.raises(ValueError, match=r"'make_coffee' mid-task.*assemble_package.*stack_cup"):
        record_takeovers(HoldStill, tmp_path, TakeoverConfig(task="make_coffee", episodes=1))


@pytest.mark.parametrize(
    ("task", "seconds", "notes"),
    [
        # the policy (here the expert itself) has the transparent part up and its black grasp closing
        ("assemble_package", 6.0, ["takeover: the package_clear is in the left hand",
                                   "right: takeover: the grasp under way on the package_black completed"]),
        # the coffee is poured (latched) and the kettle is in the right hand: only the water is poured
        ("make_coffee", 11.0, ["takeover: the coffee is poured",
                               "takeover: the kettle is in the right hand"]),
    ],
)  # fmt: skip
def test_the_bimanual_experts_take_over_mid_task(task, seconds, notes, tmp_path):
    cfg = TakeoverConfig(task=task, episodes=1, seed=0, policy_seconds=(seconds, seconds), max_seconds=45.0,
                         image_size=64)  # fmt: skip
    (res,) = record_takeovers(lambda rig: ScriptedEvalPolicy(rig, task), tmp_path, cfg, log=lambda _: None)
    assert res.notes == notes
    assert res.success and res.expert_finished and res.takeover_frame == round(30 * seconds)
    with h5py.File(res.path, "r") as f:
        assert all(json.loads(f.attrs["stages"]).values())


def test_labels_from_frame_outside_the_episode_is_named(held, tmp_path):
    _, (res,) = held
    bad = tmp_path / "episode_000000.h5"
    bad.write_bytes(res.path.read_bytes())
    with h5py.File(bad, "r+") as f:
        f.attrs[schema.LABELS_FROM_FRAME] = res.frames
    with pytest.raises(EpisodeFormatError, match=f"labels_from_frame {res.frames} outside"):
        EpisodeDataset(tmp_path)


def test_lima_takeover_records_corrections_after_a_trained_run(episodes_64, tmp_path):
    from lima.configuration_lima import preset
    from lima.trainer import TrainConfig, train
    from workflows.lima_cli import main

    cfg = preset("tiny", image_size=64, chunk=16, intent_lag=8)
    tc = TrainConfig(
        steps=2, batch_size=2, warmup_steps=1, decay_steps=2, num_workers=0, log_every=1, tokenizer_steps=2
    )
    run = train(episodes_64, tmp_path / "run", cfg, tc, progress=False)
    out = tmp_path / "corrections"
    argv = ["takeover", "--policy", str(run), "--episodes", "1", "--seed", "11", "--out", str(out)]
    assert main([*argv, "--policy-seconds", "0.5", "0.5", "--max-seconds", "25"]) == 0
    (path,) = sorted(out.glob("episode_*.h5"))
    ep = load_episode(path, images=True)
    assert ep["attrs"]["operator"] == "takeover:lima:run" and int(ep["attrs"]["seed"]) == 11
    assert int(ep["attrs"][schema.LABELS_FROM_FRAME]) == 15
    assert ep["images"]["head"].shape[1:] == (64, 64, 3)  # the run's view size, taken from its config
    assert len(EpisodeDataset(out)) == ep["state"].shape[0] - 15
    assert main(["takeover", "--policy", "scripted", "--out", str(out)]) == 2  # a policy must be trained


class _LowersOffAxisAndHolds(StackCupExpert):
    """A policy's failure, played by the expert: the red cup carried ``off`` m off the blue cup's axis,
    lowered until the walls (or the rim) meet, and held there with the hand still closed."""

    off = 0.0

    def _carry_and_place(self, nest: float) -> Iterator[None]:
        R = self.script["right"]
        cup_from_wrist = self.body_pos(PICK) - self.T_base_wrist("right")[:3, 3]
        above = self.body_pos(BASE) + [self.off, 0.0, nest + 0.10] - cup_from_wrist
        R.add(1.8, self._wrist_at(above))
        R.add(0.3)
        yield
        cup = self.rig.task.cup
        T_w, _ = R.last
        T_w[2, 3] -= nest + 0.10 - (min(cup.nest_height(self.off), cup.height) - 0.004)  # 4 mm past the catch
        R.add(1.4, T_w)
        R.add(30.0)  # and never lets go
        yield


class _HolderPolicy(ScriptedEvalPolicy):
    def __init__(self, rig, off: float):
        super().__init__(rig, "stack_cup")
        self.name, self.off = "holder", off

    def reset(self, seed: int, instruction: str) -> None:
        super().reset(seed, instruction)
        self._expert = _LowersOffAxisAndHolds(self.rig, profile=self.profile, seed=seed)
        self._expert.off = self.off
        self.source = ExpertOperator(self._expert)


@pytest.mark.parametrize(
    ("off", "note"),
    [(0.005, "letting go"), (0.015, "lifting it clear")],
)
def test_a_cup_held_on_the_blue_cup_is_let_go_near_the_axis_and_placed_again_far_off(off, note, tmp_path):
    cfg = TakeoverConfig(episodes=1, seed=0, policy_seconds=(11.0, 11.0), max_seconds=30.0, image_size=64)
    (res,) = record_takeovers(lambda rig: _HolderPolicy(rig, off), tmp_path, cfg, log=lambda _: None)
    (first,) = [n for n in res.notes if n.startswith("takeover:")]
    assert first.startswith("takeover: the cup rests on the blue cup") and first.endswith(note), res.notes
    with h5py.File(res.path, "r") as f:
        red = f[f"{schema.FRAMES}/{schema.OBJECT_POSES}"][:, 0, :3]
        blue = f[f"{schema.FRAMES}/{schema.OBJECT_POSES}"][:, 1, :3]
    k = res.takeover_frame
    assert np.hypot(*(red[k] - blue[k])[:2]) > 0.003  # the policy left it off the axis, above the nest
    assert res.success and res.expert_finished and not res.done_before_takeover
    assert np.hypot(*(red[-1] - blue[-1])[:2]) < 0.002  # and the expert left it on the axis, nested


def test_on_its_cue_the_expert_takes_over_where_the_policy_is_stuck(tmp_path):
    # the policy lowers the cup onto the blue cup 5 mm off the axis and holds it: the cue (the cup resting
    # on the blue cup in the hand) holds from the catch on, and the expert steps in 2 s later, long
    # before the drawn 25 s
    cfg = TakeoverConfig(episodes=1, seed=0, policy_seconds=(25.0, 25.0), max_seconds=40.0, image_size=64,
                         cue_seconds=2.0)  # fmt: skip
    (res,) = record_takeovers(lambda rig: _HolderPolicy(rig, 0.005), tmp_path, cfg, log=lambda _: None)
    assert res.cue == "the cup rests on the blue cup in the hand"
    assert 30 * 6 < res.takeover_frame < 30 * 14, res.takeover_frame
    assert inspect_episode(res.path).labels_from_frame == res.takeover_frame
    assert res.success and res.expert_finished and res.notes[0].endswith("letting go")


def test_the_cue_does_not_fire_on_the_experts_own_stacking(tmp_path):
    # the expert's own demonstration rests the cup in the blue one with the hand on it for about 1.5 s
    # (lowered in, then opened over 1 s): a 2 s cue never fires on it
    cfg = TakeoverConfig(episodes=1, seed=0, policy_seconds=(17.0, 17.0), max_seconds=25.0, image_size=64,
                         cue_seconds=2.0)  # fmt: skip
    (res,) = record_takeovers(
        lambda rig: ScriptedEvalPolicy(rig, "stack_cup"), tmp_path, cfg, log=lambda _: None
    )
    assert res.cue == "" and res.takeover_frame == 17 * 30 and res.done_before_takeover


def test_a_cue_is_asked_only_of_an_expert_that_has_one(tmp_path):
    with pytest.raises(ValueError, match="cue_seconds must be > 0"):
        TakeoverConfig(cue_seconds=0.0)
    with pytest.raises(
        ValueError, match=r"'make_coffee' has no takeover cue; those with one: \['stack_cup'\]"
    ):
        record_takeovers(HoldStill, tmp_path, TakeoverConfig(task="make_coffee", episodes=1, cue_seconds=1.0))


class _KnockedOver(HoldStill):
    """A policy that has knocked ``cup`` onto its side where it stood, and then holds still."""

    name = "knocker"

    def __init__(self, rig, cup: str):
        super().__init__(rig)
        self.cup = cup

    def reset(self, seed: int, instruction: str) -> None:
        stood = self.rig.object_poses()[self.cup][:3]
        rim = self.rig.task.cup.top_radius  # lying on its side, the rim is the widest part
        on_side = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]  # 90 deg about x; it falls the rest
        self.rig.task.place(self.rig.data, self.cup, stood + [0.0, 0.0, rim + 0.002], on_side)


@pytest.mark.parametrize(
    ("cup", "why"),
    [(PICK, "the red cup is knocked over"), (BASE, "the blue cup is knocked over")],
)
def test_the_expert_gives_up_at_once_on_a_knocked_over_cup(cup, why, tmp_path):
    # its side grasp cannot right a cup: re-grasping one only pushes it about until the time is up
    cfg = TakeoverConfig(episodes=1, seed=0, policy_seconds=(1.0, 1.0), max_seconds=25.0, image_size=64)
    (res,) = record_takeovers(lambda rig: _KnockedOver(rig, cup), tmp_path, cfg, log=lambda _: None)
    (note,) = res.notes
    assert note.startswith(f"takeover: {why} (") and note.endswith("deg from upright): giving up"), note
    assert res.expert_finished and not res.success
    assert res.frames == res.takeover_frame + 1  # the episode ends where the expert took over
