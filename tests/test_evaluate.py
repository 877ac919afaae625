"""workflows.evaluate: closed-loop trials, the paper's metrics, reports, videos and per-trial logs."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from lima.configuration_lima import preset
from lima.trainer import TrainConfig, train
from robots.tasks.stack_cup import BASE, PICK
from workflows.eval_policies import LimaEvalPolicy, ReplayEvalPolicy, ScriptedEvalPolicy, choose_policy
from workflows.eval_policy import EvalPolicy
from workflows.evaluate import EvalConfig, EvalReport, TrialResult, evaluate


def _trial(i: int, stages: tuple[bool, bool], success: bool) -> TrialResult:
    reached = dict(zip(("grasp_cup", "stack_cup"), stages, strict=True))
    return TrialResult(i, i, success, reached, sum(stages) / 2, 10, 1.0, 1.0, {"amortized_s": 0.05})


def test_report_computes_sr_psr_and_stage_rates_as_the_paper_defines_them():
    trials = [_trial(0, (True, True), True), _trial(1, (True, False), False)]
    trials.append(_trial(2, (False, False), False))
    rep = EvalReport("p", "stack_cup", "", ("grasp_cup", "stack_cup"), {}, trials)
    assert rep.success_rate == pytest.approx(1 / 3)
    assert rep.progress_success_rate == pytest.approx(0.5)  # (1 + 0.5 + 0) / 3
    assert rep.stage_rates() == pytest.approx({"grasp_cup": 2 / 3, "stack_cup": 1 / 3})
    assert rep.inference_time_s() == pytest.approx(0.05)
    tables = rep.format_tables()
    assert "| p | 33.3% | 50.0% | 50.0 |" in tables
    assert "| p | 66.7 | 33.3 | 50.0 |" in tables


def test_eval_config_names_bad_values():
    with pytest.raises(ValueError, match="trials"):
        EvalConfig(trials=0)
    with pytest.raises(ValueError, match="execute_steps"):
        EvalConfig(execute_steps=0)


class _PlacesTheCups(EvalPolicy):
    """Holds the arms still and puts the red cup in the blue one (or beside it) by hand, per call: the
    stack is made on the calls in ``stacked`` (a set of call indices) and undone on the others."""

    name = "places_the_cups"
    needs_images = False

    def __init__(self, rig, stacked):
        self.rig, self.stacked, self.calls = rig, stacked, 0

    def reset(self, seed: int, instruction: str) -> None:
        self.calls = 0

    def act(self, observation) -> np.ndarray:
        task = self.rig.task
        blue = self.rig.object_poses()[BASE][:3]
        if self.calls in self.stacked:
            task.place(self.rig.data, PICK, blue + [0.0, 0.0, task.cup.nest_height()])
        else:
            task.place(self.rig.data, PICK, blue + [0.0, 0.15, 0.0])
        self.calls += 1
        return np.repeat(observation.q[None], 10, axis=0)  # hold still for 10 steps


def test_a_trial_ends_only_once_success_has_held_for_the_settle_time(tmp_path):
    # stacked on the first 5 steps, undone for 60, then stacked for good: a success that held for a
    # moment neither ends the trial (the old rule judged it a failure 30 steps after the first success)
    # nor counts; the trial runs on and ends 30 steps (1 s) after the stack that holds
    stacked = set(range(5)) | set(range(65, 10_000))
    cfg = EvalConfig(trials=1, seed=0, execute_steps=1, video_trials=0, max_seconds=10.0)
    rep = evaluate(lambda rig: _PlacesTheCups(rig, stacked), tmp_path, cfg, log=lambda m: None)
    t = rep.trials[0]
    assert t.success
    assert 65 + 30 <= t.steps <= 65 + 30 + 5  # the held stack's first step plus the settle
    never = set(range(5))  # stacked for a moment only: runs to the time limit, and fails
    rep = evaluate(lambda rig: _PlacesTheCups(rig, never), tmp_path / "never", cfg, log=lambda m: None)
    assert not rep.trials[0].success and rep.trials[0].steps == 300
    m = rep.trials[0].measures  # it was stacked, and ended beside the blue cup
    assert m["cup_offset_m_min"] < 0.005 and m["cup_offset_m_final"] > 0.1


def test_an_ensembled_rollout_asks_the_policy_every_step_and_a_plain_one_every_chunk(tmp_path):
    never = set()  # never stacked: every trial runs to its limit
    cfg = EvalConfig(trials=1, seed=0, execute_steps=1, ensemble=0.01, video_trials=0, max_seconds=1.0)
    policies = []

    def make(rig):
        policies.append(_PlacesTheCups(rig, never))
        return policies[-1]

    evaluate(make, tmp_path / "ens", cfg, log=lambda m: None)
    assert policies[-1].calls == 30  # 1 s at 30 fps
    evaluate(make, tmp_path / "e8", EvalConfig(trials=1, video_trials=0, max_seconds=1.0), log=lambda m: None)
    assert policies[-1].calls == 4  # 8 of each 10-step chunk: asked on steps 0, 8, 16 and 24
    with pytest.raises(ValueError, match="execute_steps must be 1"):
        EvalConfig(execute_steps=8, ensemble=0.01)


def test_scripted_expert_succeeds_and_the_trial_is_logged_and_filmed(tmp_path):
    cfg = EvalConfig(trials=1, seed=3, image_size=64, video_trials=1)
    rep = evaluate(lambda rig: ScriptedEvalPolicy(rig, "stack_cup"), tmp_path, cfg, log=lambda m: None)
    t = rep.trials[0]
    assert t.success and all(t.stages.values()) and t.progress == 1.0
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["summary"]["SR"] == 1.0
    assert doc["summary"]["stage_rates"] == {"grasp_cup": 1.0, "stack_cup": 1.0}
    log = np.load(tmp_path / "trials" / "trial_000.npz")
    assert log["action"].shape == (t.steps, 56) and log["state"].shape == (t.steps, 56)
    assert list(log["object_names"]) == ["cup_red", "cup_blue"] and log["objects"].shape == (t.steps, 14)
    red_xy, blue_xy = log["objects"][-1, :2], log["objects"][-1, 7:9]
    assert np.linalg.norm(red_xy - blue_xy) <= 0.015  # the expert left the red cup in the blue one
    m = t.measures  # the expert carries the cup over the blue one's rim and leaves it in its axis
    assert m["red_height_m_max"] > 0.085 and m["cup_offset_m_final"] <= 0.015 <= m["cup_offset_m_max"]
    assert 0 < m["right_arm_target_step_rad"] < 0.05 and 0 < m["right_hand_target_step_rad"] < 0.05
    assert m["left_arm_target_step_rad"] == 0.0  # Stack Cup is one-handed: the left side holds still
    assert doc["summary"]["measures_mean"]["cup_offset_m_final"] == m["cup_offset_m_final"]
    stages = log["stages"]  # latched: once reached, a stage stays reached
    assert stages.shape == (t.steps, 2) and np.all(np.diff(stages.astype(int), axis=0) >= 0)
    cap = cv2.VideoCapture(t.video)
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    assert n == t.steps  # one frame per control step


@pytest.fixture(scope="module")
def demonstration(tmp_path_factory):
    """One complete expert demonstration (the expert ends the episode), seed 7."""
    from conftest import record_episodes

    return record_episodes(tmp_path_factory.mktemp("demo"), episodes=1, seconds=25.0, image_size=32, seed=7)


def test_replaying_a_recorded_success_succeeds_again(demonstration, tmp_path):
    from recorder.episode_file import load_episode

    ep = load_episode(next(demonstration.glob("episode_*.h5")), images=False)
    assert ep["attrs"]["success"] and int(ep["attrs"]["seed"]) == 7
    choice = choose_policy(f"replay:{demonstration}", "stack_cup")
    assert choice.seeds == [7]
    rep = evaluate(choice.make, tmp_path, EvalConfig(trials=1, video_trials=0), seeds=choice.seeds)
    assert rep.trials[0].seed == 7 and rep.trials[0].success
    with pytest.raises(ValueError, match="not 'assemble_package'"):
        choose_policy(f"replay:{demonstration}", "assemble_package")
    with pytest.raises(ValueError, match="no finished episode"):
        ReplayEvalPolicy(tmp_path / "nothing")


def test_a_tiny_checkpoint_evaluates_to_a_well_formed_report(episodes_64, tmp_path):
    cfg = preset("tiny", image_size=64, chunk=16, intent_lag=8)
    tc = TrainConfig(
        steps=2, batch_size=2, warmup_steps=1, decay_steps=2, num_workers=0, log_every=1, tokenizer_steps=2
    )
    run = train(episodes_64, tmp_path / "run", cfg, tc, progress=False)
    choice = choose_policy(str(run), "stack_cup")
    assert choice.image_size == 64
    ec = EvalConfig(trials=2, max_seconds=1.0, image_size=64, video_trials=0, execute_steps=4)
    rep = evaluate(choice.make, tmp_path / "eval", ec, log=lambda m: None)
    doc = json.loads((tmp_path / "eval" / "report.json").read_text())
    assert doc["policy"] == "lima:run" and doc["summary"]["trials"] == 2
    assert 0.0 <= doc["summary"]["SR"] <= 1.0
    assert set(doc["summary"]["stage_rates"]) == {"grasp_cup", "stack_cup"}
    for t in doc["trials"]:
        assert t["steps"] == 30 and t["seed"] in (0, 1)
        # 30 steps at 4 per chunk = 8 Refiner updates; the Dreamer ran every delta_t = 4 of them
        assert t["timing"]["chunks"] == 8 and t["timing"]["amortized_s"] > 0
        assert t["timing"]["amortized_s"] == pytest.approx(
            (t["timing"]["dreamer_s"] + 4 * t["timing"]["refiner_s"]) / 4
        )
    assert rep.inference_time_s() > 0
    assert "| lima:run |" in (tmp_path / "eval" / "tables.md").read_text()
    policy = LimaEvalPolicy(run)
    try:
        assert policy.chunk == 16 and policy.needs_images
        assert policy.policy.model.bridge.config.sampling_noise == 1.0 and policy.policy.runtime.asynchronous
        assert t["timing"]["blend_skipped"] == 0  # sim time stamps place every previous chunk
    finally:
        policy.close()
    # inference overrides: deterministic bridge sampling, the Dreamer on every call
    ec1 = EvalConfig(trials=1, max_seconds=0.5, image_size=64, video_trials=0, execute_steps=4)
    choice = choose_policy(str(run), "stack_cup", sampling_noise=0.0, asynchronous=False)
    rep = evaluate(choice.make, tmp_path / "eval_det", ec1, log=lambda m: None)
    assert rep.policy == "lima:run (sampling_noise=0, asynchronous=False)"
    timing = rep.trials[0].timing  # 15 steps at 4 per chunk: 4 Refiner calls, each with a Dreamer run
    assert timing["chunks"] == 4 and timing["amortized_s"] == pytest.approx(
        timing["dreamer_s"] + timing["refiner_s"]
    )
    with pytest.raises(ValueError, match="LiMA runs only"):
        choose_policy("scripted", "stack_cup", sampling_noise=0.0)


def test_the_evaluators_rig_replays_a_recording_into_the_same_observations(episodes_64):
    """The seam between recording and closed-loop evaluation: on the episode's seed, the rig the
    evaluator builds, sent the recorded commands, observes the recorded states exactly and images that
    JPEG-encode to the recorded ones, frame by frame: a policy sees in evaluation what it trained on."""
    from recorder.episode_file import load_episode
    from recorder.image_codec import decode_jpeg, encode_jpeg
    from robots.sim_rig import SimRig, SimRigConfig

    path = sorted(episodes_64.glob("episode_*.h5"))[0]
    ep = load_episode(path)
    config = EvalConfig(image_size=64)
    size = (config.image_size, config.image_size)
    with SimRig(SimRigConfig(fps=config.fps, task=config.task, image_size=size, render=False)) as rig:
        rig.reset(int(ep["attrs"]["seed"]))
        for t in range(len(ep["action"])):
            obs = rig.observe(images=True)
            assert np.array_equal(obs.q, ep["state"][t]), t
            for cam, frames in ep["images"].items():
                live = decode_jpeg(encode_jpeg(obs.images[cam], int(ep["attrs"]["jpeg_quality"])))
                assert np.array_equal(live, frames[t]), (t, cam)
            rig.command(ep["action"][t])
            rig.step()
