"""Stack Cup's success test and progress stages on hand-made simulator states."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robots.errors import UnknownTaskError
from robots.sim_rig import SimRig
from robots.tasks import ProgressTracker, TaskStatus, make_task, task_names
from robots.tasks.stack_cup import BASE, PICK, StackCup


@pytest.fixture(scope="module")
def rig():
    r = SimRig(render=False, task="stack_cup")
    yield r
    r.close()


def _status(rig: SimRig, red, blue, red_quat=None) -> TaskStatus:
    rig.reset(0)
    task: StackCup = rig.task  # type: ignore[assignment]
    task.place(rig.data, BASE, np.asarray(blue, float))
    task.place(rig.data, PICK, np.asarray(red, float), red_quat)
    mujoco.mj_forward(rig.model, rig.data)
    return rig.task_status()


def _tip(rig: SimRig, finger: str = "index") -> np.ndarray:
    return rig.data.site_xpos[rig.model.site(f"right_{finger}_tip").id].copy()


def test_registry():
    assert "stack_cup" in task_names()
    task = make_task("stack_cup")
    assert task.stages == ("grasp_cup", "stack_cup") and "right hand" in task.instruction
    with pytest.raises(UnknownTaskError, match="stack_cup"):
        make_task("make_tea")


def test_cups_apart_on_the_table_reach_no_stage(rig):
    st = _status(rig, red=[0.40, -0.30, 0.0], blue=[0.55, -0.10, 0.0])
    assert st.stages == {"grasp_cup": False, "stack_cup": False} and not st.success


def test_lifted_cup_touching_the_right_hand_is_grasped(rig):
    rig.reset(0)
    tip = _tip(rig)
    r = rig.task.cup.outer_radius_at(0.04)  # type: ignore[union-attr]
    # put the cup's wall through the index fingertip, in the air
    st = _status(rig, red=tip + [r - 0.002, 0.0, -0.04], blue=[0.55, -0.05, 0.0])
    assert tip[2] - 0.04 > 0.02
    assert st.stages["grasp_cup"] and not st.stages["stack_cup"]


def test_lifted_cup_without_hand_contact_is_not_grasped(rig):
    st = _status(rig, red=[0.45, -0.25, 0.10], blue=[0.55, -0.05, 0.0])
    assert not st.stages["grasp_cup"]


def test_cup_on_the_table_touching_the_hand_is_not_grasped(rig):
    rig.reset(0)
    tip = _tip(rig)
    r = rig.task.cup.outer_radius_at(0.04)  # type: ignore[union-attr]
    st = _status(rig, red=[tip[0] + r - 0.002, tip[1], 0.0], blue=[0.55, -0.05, 0.0])
    # the cup stands on the table below the raised hand: not lifted, so no grasp
    assert not st.stages["grasp_cup"]


def test_nested_cup_is_stacked_and_released_is_success(rig):
    task: StackCup = rig.task  # type: ignore[assignment]
    blue = np.array([0.55, -0.05, 0.0])
    st = _status(rig, red=blue + [0.003, -0.004, task.cup.nest_height()], blue=blue)
    assert st.stages["stack_cup"] and st.success and not st.stages["grasp_cup"]


def test_misaligned_or_tilted_or_beside_is_not_stacked(rig):
    task: StackCup = rig.task  # type: ignore[assignment]
    blue = np.array([0.55, -0.05, 0.0])
    h = task.cup.nest_height()
    assert not _status(rig, red=blue + [0.03, 0.0, h], blue=blue).stages["stack_cup"]
    tilt = np.deg2rad(35)
    q = [np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0]
    assert not _status(rig, red=blue + [0.0, 0.0, h], blue=blue, red_quat=q).stages["stack_cup"]
    assert not _status(rig, red=blue + [0.0, 0.0, task.cup.height + 0.05], blue=blue).stages["stack_cup"]
    assert not _status(rig, red=blue + [0.0, 0.15, 0.0], blue=blue).stages["stack_cup"]


def test_stacked_but_still_held_is_not_success(rig):
    task: StackCup = rig.task  # type: ignore[assignment]
    rig.reset(0)
    tip = _tip(rig)
    r = task.cup.outer_radius_at(0.06)
    red = tip + [r - 0.002, 0.0, -0.06]
    blue = red - [0.0, 0.0, task.cup.nest_height()]
    st = _status(rig, red=red, blue=blue)
    assert st.stages["stack_cup"] and not st.success


def test_seeded_initial_conditions_stay_in_their_regions():
    task = StackCup()
    for seed in range(50):
        red, blue = task.sample_positions(np.random.default_rng(seed))
        assert np.linalg.norm(red - blue) >= task.min_separation
        for p, ((x0, x1), (y0, y1)) in ((red, task.red_region), (blue, task.blue_region)):
            assert x0 <= p[0] <= x1 and y0 <= p[1] <= y1


def test_progress_tracker_latches_in_order():
    tr = ProgressTracker(("grasp_cup", "stack_cup"))
    tr.update(TaskStatus({"grasp_cup": False, "stack_cup": True}, False))
    assert tr.reached == {"grasp_cup": False, "stack_cup": False}  # P2 before P1 does not count
    tr.update(TaskStatus({"grasp_cup": True, "stack_cup": False}, False))
    tr.update(TaskStatus({"grasp_cup": False, "stack_cup": False}, False))
    assert tr.reached["grasp_cup"] and tr.progress == 0.5
    tr.update(TaskStatus({"grasp_cup": False, "stack_cup": True}, True))
    assert tr.progress == 1.0 and tr.success and tr.holding
    tr.update(TaskStatus({"grasp_cup": False, "stack_cup": False}, False))
    assert tr.success and not tr.holding  # success is latched; holding is the latest status's
    tr.reset()
    assert tr.progress == 0.0 and not tr.success


def test_measures_give_the_cup_height_and_its_offset_from_the_blue_axis(rig):
    blue = np.array([0.55, -0.05, 0.0])
    _status(rig, red=blue + [0.03, -0.04, 0.12], blue=blue)  # hovering 5 cm off the axis, 12 cm up
    m = rig.task_measures()
    assert m["cup_offset_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["red_height_m"] == pytest.approx(0.12, abs=1e-9)
    assert m["red_lift_m"] == pytest.approx(0.12, abs=1e-9)  # upright: the bottom is the lowest point


def test_a_cup_knocked_over_reads_its_bottom_a_radius_up_but_not_lifted(rig):
    blue = np.array([0.55, -0.05, 0.0])
    on_side = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]  # 90 deg about x
    _status(rig, red=blue + [0.0, -0.20, 0.10], blue=blue, red_quat=on_side)
    for _ in range(400):  # let it fall and settle
        mujoco.mj_step(rig.model, rig.data)
    m = rig.task_measures()
    assert m["red_height_m"] > 0.02 and abs(m["red_lift_m"]) < 0.003
    tilt = rig.task.tilt_deg(rig.data)
    assert 80.0 < tilt[PICK] < 100.0 and tilt[BASE] < 1.0  # on its side; the blue cup stands
