"""The scripted experts solve their tasks through the whole teleop path (clutch, IK, hand map), on fixed
seeds, steady and with human-like disturbances, within the 25 s episode budget."""

from __future__ import annotations

import pytest

from retarget.retargeter import RetargetConfig, Retargeter
from robots.sim_rig import SimRig
from teleop.experts import Disturbances, ExpertOperator, make_expert
from teleop.loop import TeleopLoop

CASES = [
    ("stack_cup", 0, False),
    ("stack_cup", 1, True),
    ("assemble_package", 0, False),
    ("assemble_package", 1, True),
    ("make_coffee", 0, False),
    ("make_coffee", 3, True),  # with a do-over re-grasp of the bag
]


@pytest.mark.parametrize(("task", "seed", "disturbed"), CASES)
def test_expert_succeeds(task, seed, disturbed):
    rig = SimRig(render=False, task=task)
    try:
        rig.reset(seed)
        expert = make_expert(task, rig, disturbances=Disturbances.human() if disturbed else None, seed=seed)
        retargeter = Retargeter(expert.profile, RetargetConfig(fps=rig.fps))
        loop = TeleopLoop(rig, ExpertOperator(expert), retargeter, realtime=False)
        stats = loop.run(int(25 * rig.fps), stop=lambda: expert.finished)
        assert expert.finished, f"the plan did not finish in 25 s ({expert.notes})"
        assert rig.tracker.success and rig.tracker.progress == 1.0, (rig.tracker.reached, expert.notes)
        assert stats.ticks <= 25 * rig.fps
    finally:
        rig.close()
