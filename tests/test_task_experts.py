"""The scripted experts solve their tasks through the whole teleop path (clutch, IK, hand map), on fixed
seeds, steady and with human-like disturbances, within the 25 s episode budget."""

from __future__ import annotations

import numpy as np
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


def test_a_loose_operator_lowers_off_the_axis_and_the_cup_still_stacks():
    """``Disturbances.loose_lower_prob``: the cup is lowered several millimetres off the blue cup's axis,
    caught on its wall above the deep nest, and let go there; the tapered cups centre it."""
    rig = SimRig(render=False, task="stack_cup")
    try:
        rig.reset(7)
        loose = Disturbances(loose_lower_prob=1.0, loose_lower_m=0.008)
        expert = make_expert("stack_cup", rig, disturbances=loose, seed=7)
        retargeter = Retargeter(expert.profile, RetargetConfig(fps=rig.fps))
        offsets, depths = [], []
        red, blue = rig.task._ids["cup_red"], rig.task._ids["cup_blue"]  # type: ignore[union-attr]

        def watch() -> bool:
            d = rig.data.xpos[red] - rig.data.xpos[blue]
            offsets.append(float(np.hypot(d[0], d[1])))
            depths.append(float(d[2]))
            return expert.finished

        loop = TeleopLoop(rig, ExpertOperator(expert), retargeter, realtime=False)
        loop.run(int(25 * rig.fps), stop=watch)
        lowered = [n for n in expert.notes if n.startswith("lowered")]
        assert len(lowered) == 1, expert.notes
        assert rig.tracker.success, (rig.tracker.reached, expert.notes)
    finally:
        rig.close()
    cup = rig.task.cup  # type: ignore[union-attr]
    offsets, depths = np.array(offsets), np.array(depths)
    over = int(np.argmax(depths > cup.height))  # first carried over the blue rim
    first = over + int(np.argmax(depths[over:] < cup.height))  # then its bottom sank below the rim
    # while it sank in it was off the axis by more than the steady expert's 4 mm, so it caught higher up
    # than the deep nest (nest_height() above the blue cup's bottom) ...
    assert over > 0 and first > over
    assert offsets[first : first + 10].min() > 0.0025
    caught = depths[first : first + 15].min()
    assert caught > cup.nest_height() + 0.01
    # ... and once let go it centred and sank in, centimetres deeper than where it had caught
    assert offsets[-1] < 0.004 and depths[-1] < caught - 0.02
