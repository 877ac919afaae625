"""Assemble Package's stages and success test on hand-made simulator states."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robots.sim_rig import SimRig
from robots.tasks import make_task, task_names
from robots.tasks.assemble_package import BLACK, CLEAR, AssemblePackage


@pytest.fixture(scope="module")
def rig():
    r = SimRig(render=False, task="assemble_package")
    yield r
    r.close()


def _status(rig: SimRig, black, clear, clear_quat=None):
    rig.reset(0)
    task: AssemblePackage = rig.task  # type: ignore[assignment]
    task.place(rig.data, BLACK, np.asarray(black, float))
    task.place(rig.data, CLEAR, np.asarray(clear, float), clear_quat)
    mujoco.mj_forward(rig.model, rig.data)
    return rig.task_status()


def _tip(rig: SimRig, side: str) -> np.ndarray:
    return rig.data.site_xpos[rig.model.site(f"{side}_index_tip").id].copy()


def _seated(rig: SimRig, black: np.ndarray) -> np.ndarray:
    """The transparent part dropped into the black one and settled there (physics decides the seat)."""
    rig.reset(0)
    task: AssemblePackage = rig.task  # type: ignore[assignment]
    task.place(rig.data, BLACK, black)
    task.place(rig.data, CLEAR, black + [0, 0, task.seat_height() + 0.03])
    for _ in range(300):
        mujoco.mj_step(rig.model, rig.data)
    return rig.data.xpos[rig.model.body(CLEAR).id].copy()


def test_registered_with_the_papers_stages():
    assert "assemble_package" in task_names()
    task = make_task("assemble_package")
    assert task.stages == ("pick_black", "pick_transparent", "combine")
    assert "right hand" in task.instruction and "left hand" in task.instruction


def test_parts_apart_on_the_table_reach_nothing(rig):
    st = _status(rig, black=[0.42, -0.25, 0.0], clear=[0.44, 0.25, 0.0])
    assert not any(st.stages.values()) and not st.success


def test_lifted_parts_touching_their_hands_are_picked(rig):
    rig.reset(0)
    task: AssemblePackage = rig.task  # type: ignore[assignment]
    r_tip, l_tip = _tip(rig, "right"), _tip(rig, "left")
    # each part's wall through its hand's index fingertip, in the air (home hands are 0.2 m up)
    rb, rc = task.black.outer_radius_at(0.04), task.clear.outer_radius_at(0.04)
    st = _status(rig, black=r_tip + [rb - 0.002, 0, -0.04], clear=l_tip + [rc - 0.002, 0, -0.04])
    assert st.stages["pick_black"] and st.stages["pick_transparent"] and not st.stages["combine"]


def test_a_part_in_the_wrong_hand_or_on_the_table_is_not_picked(rig):
    rig.reset(0)
    task: AssemblePackage = rig.task  # type: ignore[assignment]
    l_tip = _tip(rig, "left")
    rb = task.black.outer_radius_at(0.04)
    st = _status(rig, black=l_tip + [rb - 0.002, 0, -0.04], clear=[0.44, 0.25, 0.0])
    assert not st.stages["pick_black"]  # the left hand holds the black part
    st = _status(rig, black=[0.45, -0.25, 0.10], clear=[0.44, 0.25, 0.0])
    assert not st.stages["pick_black"]  # up in the air, but nobody holds it


def test_transparent_part_settled_in_the_black_one_is_combined_and_success(rig):
    black = np.array([0.47, -0.08, 0.0])
    clear = _seated(rig, black)
    st = rig.task_status()
    assert np.hypot(*(clear - black)[:2]) < 0.004
    assert st.stages["combine"] and st.success


def test_hovering_offset_or_tilted_is_not_combined(rig):
    task: AssemblePackage = rig.task  # type: ignore[assignment]
    black = np.array([0.47, -0.08, 0.0])
    seat = _seated(rig, black) - black
    # the same depth without touching the black part (the black part moved aside)
    assert not _status(rig, black=black + [0.0, 0.15, 0.0], clear=black + seat).stages["combine"]
    # resting on the rim, barely inserted
    assert not _status(rig, black=black, clear=black + [0, 0, task.black.height]).stages["combine"]
    tilt = np.deg2rad(30)
    q = [np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0]
    assert not _status(rig, black=black, clear=black + seat, clear_quat=q).stages["combine"]


def test_combined_but_still_held_by_the_left_hand_is_not_success(rig):
    task: AssemblePackage = rig.task  # type: ignore[assignment]
    black = np.array([0.47, -0.08, 0.0])
    seat = _seated(rig, black) - black
    rig.reset(0)
    l_tip = _tip(rig, "left")
    rc = task.clear.outer_radius_at(0.10)
    clear = l_tip + [rc - 0.002, 0.0, -0.10]
    st = _status(rig, black=clear - seat, clear=clear)
    assert st.stages["combine"] and not st.success


def test_seeded_initial_conditions_stay_in_their_regions():
    task = AssemblePackage()
    for seed in range(50):
        black, clear = task.sample_positions(np.random.default_rng(seed))
        for p, ((x0, x1), (y0, y1)) in ((black, task.black_region), (clear, task.clear_region)):
            assert x0 <= p[0] <= x1 and y0 <= p[1] <= y1
    a, b = (task.sample_positions(np.random.default_rng(7)) for _ in range(2))
    assert np.allclose(a, b)


def test_place_rejects_an_unknown_part(rig):
    with pytest.raises(ValueError, match="unknown part"):
        rig.task.place(rig.data, "lid", np.zeros(3))  # type: ignore[union-attr]


def test_measures_give_the_part_lifts_and_the_sleeves_offset_and_depth(rig):
    black = np.array([0.45, -0.05, 0.10])
    _status(rig, black=black, clear=black + [0.03, -0.04, 0.06])  # 5 cm off the axis, 6 cm above its bottom
    m = rig.task_measures()
    assert m["black_lift_m"] == pytest.approx(0.10, abs=1e-9)
    assert m["clear_lift_m"] == pytest.approx(0.16, abs=1e-9)
    assert m["part_offset_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["part_depth_m"] == pytest.approx(0.06, abs=1e-9)


def test_a_part_knocked_over_on_the_table_is_not_lifted(rig):
    task: AssemblePackage = rig.task  # type: ignore[assignment]
    on_side = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]  # 90 deg about x: lying on its side
    _status(rig, black=[0.45, -0.25, 0.0005], clear=[0.45, 0.25, 0.10], clear_quat=on_side)
    for _ in range(400):  # let it fall and settle
        mujoco.mj_step(rig.model, rig.data)
    p_clear = rig.data.xpos[rig.model.body(CLEAR).id]
    assert p_clear[2] > 0.02  # its bottom centre is about a radius up ...
    assert abs(rig.task_measures()["clear_lift_m"]) < 0.003  # ... but it lies on the table
    assert rig.task_measures()["clear_lift_m"] < task.lift_height


def test_a_part_knocked_over_against_the_hand_is_not_picked(rig):
    """The failure that once passed for P1: a part lying on its side, propped on the fingers just off the
    table, has its bottom centre a radius (about 3 cm) up, above ``lift_height``; its lowest point is not."""
    from robots.keyframe_ik import solve_wrist_pose
    from teleop.experts.side_grasp import SideGrasp

    rig.reset(0)
    task: AssemblePackage = rig.task  # type: ignore[assignment]
    T = SideGrasp("right").T_base_wrist(np.array([0.45, -0.20, 0.03]))
    res = solve_wrist_pose(rig.model, rig.target, "right", T[:3, 3], T[:3, :3])
    assert res.converged
    rig.set_joint_positions(res.q)
    tip = _tip(rig, "right")
    c, sn = np.cos(np.deg2rad(84)), np.sin(np.deg2rad(84))  # 84 deg about x, as the trial logs had it
    R = np.array([[1, 0, 0], [0, c, -sn], [0, sn, c]])
    # its wall through the fingertip, 2 cm up its axis
    p = tip - R[:, 0] * (task.black.outer_radius_at(0.02) - 0.002) - R[:, 2] * 0.02
    p[2] += task.lift_height - task.black.lowest_z(p, R) - 0.01  # its lowest point 1 cm under lift_height
    task.place(rig.data, BLACK, p, [np.cos(np.deg2rad(42)), np.sin(np.deg2rad(42)), 0.0, 0.0])
    mujoco.mj_forward(rig.model, rig.data)
    tags = task._tags.pairs(rig.data)  # type: ignore[union-attr]
    lowest = rig.task_measures()["black_lift_m"]
    assert ("black", "right_hand") in tags and ("black", "table") not in tags, tags
    assert p[2] > task.lift_height > lowest  # the bottom centre is high enough, the part is not lifted
    assert not rig.task_status().stages["pick_black"]
