"""Make Coffee's stages and success test on hand-made simulator states (pours need time: the task's
timers run on simulation time, so the tests advance ``data.time``)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robots.keyframe_ik import solve_wrist_pose
from robots.sim_rig import SimRig
from robots.tasks import make_task, task_names
from robots.tasks.make_coffee import BAG, CUP, KETTLE, MakeCoffee
from teleop.experts.side_grasp import SideGrasp


@pytest.fixture(scope="module")
def rig():
    r = SimRig(render=False, task="make_coffee")
    yield r
    r.close()


def _tip(rig: SimRig, side: str) -> np.ndarray:
    return rig.data.site_xpos[rig.model.site(f"{side}_index_tip").id].copy()


def _tilted(deg: float) -> list[float]:
    a = np.deg2rad(deg) / 2
    return [np.cos(a), 0.0, np.sin(a), 0.0]  # about +y: the top tips toward +x


def _pour_state(rig: SimRig, name: str, side: str, deg: float = 100.0, cup_shift=(0.0, 0.0)) -> MakeCoffee:
    """``name`` tipped ``deg`` with its bottom against ``side``'s index tip, the cup under its lip."""
    task: MakeCoffee = rig.task  # type: ignore[assignment]
    R_axis = np.array([np.sin(np.deg2rad(deg)), 0.0, np.cos(np.deg2rad(deg))])
    task.place(rig.data, name, _tip(rig, side) + 0.002 * R_axis, _tilted(deg))
    mujoco.mj_forward(rig.model, rig.data)
    lip = task.lip(rig.data, name)
    task.place(rig.data, CUP, np.array([lip[0] + cup_shift[0], lip[1] + cup_shift[1], 0.0005]))
    mujoco.mj_forward(rig.model, rig.data)
    return task


def _evaluate_at(rig: SimRig, t: float):
    rig.data.time = t
    return rig.task_status()


def test_registered_with_the_papers_stages():
    assert "make_coffee" in task_names()
    task = make_task("make_coffee")
    assert task.stages == ("pour_coffee", "pour_water", "hand_over")
    assert "left hand" in task.instruction and "right hand" in task.instruction


def test_initial_state_reaches_nothing(rig):
    rig.reset(3)
    st = rig.task_status()
    assert not any(st.stages.values()) and not st.success


def test_a_held_tipped_bag_over_the_cup_pours_after_the_pour_time(rig):
    rig.reset(0)
    task = _pour_state(rig, BAG, "left")
    assert not _evaluate_at(rig, 0.0).stages["pour_coffee"]
    assert not _evaluate_at(rig, 0.5).stages["pour_coffee"]
    st = _evaluate_at(rig, task.pour_time + 0.01)
    assert st.stages["pour_coffee"] and not st.stages["pour_water"]


def test_no_pour_when_upright_beside_the_cup_or_in_the_wrong_hand(rig):
    for kwargs in ({"deg": 40.0}, {"cup_shift": (0.08, 0.0)}):
        rig.reset(0)
        _pour_state(rig, BAG, "left", **kwargs)
        _evaluate_at(rig, 0.0)
        assert not _evaluate_at(rig, 2.0).stages["pour_coffee"], kwargs
    rig.reset(0)
    _pour_state(rig, BAG, "right")  # the bag is the left hand's
    _evaluate_at(rig, 0.0)
    assert not _evaluate_at(rig, 2.0).stages["pour_coffee"]


def test_a_broken_off_pour_starts_over(rig):
    rig.reset(0)
    task = _pour_state(rig, KETTLE, "right")
    _evaluate_at(rig, 0.0)
    assert not _evaluate_at(rig, 0.6).stages["pour_water"]
    task.place(rig.data, KETTLE, np.array([0.42, -0.25, 0.0005]))  # set down upright: the pour breaks off
    mujoco.mj_forward(rig.model, rig.data)
    assert not _evaluate_at(rig, 0.7).stages["pour_water"]
    _pour_state(rig, KETTLE, "right")
    assert not _evaluate_at(rig, 0.8).stages["pour_water"]  # it restarts here
    assert not _evaluate_at(rig, 1.6).stages["pour_water"]  # 0.8 s since then: 1.4 s in all
    assert _evaluate_at(rig, 1.85).stages["pour_water"]


def _cup_in_left_hand_at(rig: SimRig, goal: np.ndarray, reset: bool = True) -> np.ndarray:
    """The left hand posed beside ``goal`` (keyframe IK), the cup's wall through its index tip."""
    if reset:
        rig.reset(0)
    T = SideGrasp("left").T_base_wrist(goal)
    res = solve_wrist_pose(rig.model, rig.target, "left", T[:3, 3], T[:3, :3])
    assert res.converged
    rig.set_joint_positions(res.q)
    task: MakeCoffee = rig.task  # type: ignore[assignment]
    tip = _tip(rig, "left")
    cup = tip + [task.cup.outer_radius_at(0.04) - 0.002, 0.0, -0.04]
    task.place(rig.data, CUP, cup)
    mujoco.mj_forward(rig.model, rig.data)
    return cup


def test_cup_held_in_the_zone_is_handed_over_and_success_needs_both_pours_first(rig):
    task: MakeCoffee = rig.task  # type: ignore[assignment]
    cup = _cup_in_left_hand_at(rig, np.array([0.66, 0.0, 0.15]))
    (x0, x1), (y0, y1), (z0, z1) = task.target_zone
    assert x0 <= cup[0] <= x1 and y0 <= cup[1] <= y1 and z0 <= cup[2] <= z1  # the state is what we meant
    st = rig.task_status()
    assert st.stages["hand_over"] and not st.success  # nothing was poured in this episode
    # both pours first, in order, then the hand-over
    rig.reset(0)
    _pour_state(rig, BAG, "left")
    _evaluate_at(rig, 0.0)
    _evaluate_at(rig, 1.1)
    _pour_state(rig, KETTLE, "right")
    _evaluate_at(rig, 1.2)
    assert _evaluate_at(rig, 2.3).stages["pour_water"]
    task.place(rig.data, BAG, np.array([0.42, 0.25, 0.0005]))
    task.place(rig.data, KETTLE, np.array([0.42, -0.25, 0.0005]))
    _cup_in_left_hand_at(rig, np.array([0.66, 0.0, 0.15]), reset=False)
    assert _evaluate_at(rig, 2.4).success
    rig.reset(0)  # a new episode forgets the pours
    _cup_in_left_hand_at(rig, np.array([0.66, 0.0, 0.15]))
    assert not rig.task_status().success


def test_cup_outside_the_zone_or_on_the_table_is_not_handed_over(rig):
    _cup_in_left_hand_at(rig, np.array([0.45, 0.0, 0.15]))
    assert not rig.task_status().stages["hand_over"]
    rig.reset(0)
    rig.task.place(rig.data, CUP, np.array([0.64, 0.1, 0.0005]))  # type: ignore[union-attr]
    mujoco.mj_forward(rig.model, rig.data)
    assert not rig.task_status().stages["hand_over"]


def test_seeded_initial_conditions_stay_in_their_regions():
    task = MakeCoffee()
    regions = {BAG: task.bag_region, KETTLE: task.kettle_region, CUP: task.cup_region}
    for seed in range(30):
        for name, p in task.sample_positions(np.random.default_rng(seed)).items():
            (x0, x1), (y0, y1) = regions[name]
            assert x0 <= p[0] <= x1 and y0 <= p[1] <= y1


def test_place_rejects_an_unknown_object(rig):
    with pytest.raises(ValueError, match="unknown object"):
        rig.task.place(rig.data, "teapot", np.zeros(3))  # type: ignore[union-attr]


def test_measures_give_each_containers_tilt_and_lip_offset_and_the_cups_distance_to_the_zone(rig):
    rig.reset(0)
    task = _pour_state(rig, BAG, "left", deg=100.0, cup_shift=(0.03, -0.04))
    m = rig.task_measures()
    assert m["bag_tilt_deg"] == pytest.approx(100.0, abs=1e-6)
    assert m["bag_lip_offset_m"] == pytest.approx(0.05, abs=1e-6)
    assert m["kettle_tilt_deg"] == pytest.approx(0.0, abs=1e-3)  # still standing where the reset put it
    (x0, _), (y0, _), (z0, _) = task.target_zone
    cup = rig.data.xpos[rig.model.body(CUP).id]
    below_zone = np.maximum(0.0, [x0 - cup[0], y0 - cup[1], z0 - cup[2]])  # the reset's cup: short of it
    assert m["cup_zone_m"] == pytest.approx(np.linalg.norm(below_zone))
    assert m["cup_zone_m"] > 0.0
    inside = np.array([np.mean(r) for r in task.target_zone])
    task.place(rig.data, CUP, inside)
    mujoco.mj_forward(rig.model, rig.data)
    assert rig.task_measures()["cup_zone_m"] == 0.0
