"""A scripted joint-space Stack Cup trajectory for the simulated rig (demo and smoke tests).

It reads the cup positions from the simulator, solves wrist keyframes with :mod:`robots.keyframe_ik`
and blends them with minimum jerk: approach the red cup from behind with the palm facing it, wrap the
fingers around it, lift, carry it over the blue cup, lower it in, let go and back away. It is an
open-loop script, not a policy: it is not guaranteed to succeed on every seed.
"""

from __future__ import annotations

import numpy as np

from robots.errors import TaskSetupError
from robots.joint_trajectory import JointTrajectory
from robots.keyframe_ik import solve_wrist_pose
from robots.layout import HAND_SLICES
from robots.sharpa_wave import HAND_JOINTS
from robots.sim_rig import SimRig
from robots.tasks.stack_cup import BASE, PICK

# Right-hand wrist orientation for a side power grasp: palm normal (+x_hand) along +x, fingers
# (+z_hand) along -y, so the thumb side (+y_hand) points up.
R_GRASP = np.stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], axis=1)
PALM_TO_CUP_AXIS = 0.062  # wrist x behind the cup axis, m
FINGER_REACH = 0.125  # wrist y beside the cup axis (along the fingers), m
GRASP_HEIGHT = 0.055  # wrist height above the cup bottom, m


def closed_hand(amount: float = 1.0) -> np.ndarray:
    """22 SharpaWave joint targets for a wrapping grasp, scaled by ``amount`` in [0, 1]."""
    q = np.zeros(len(HAND_JOINTS))
    flex = {"MCP_FE": 0.95, "PIP": 1.1, "DIP": 0.8}
    for i, name in enumerate(HAND_JOINTS):
        for key, val in flex.items():
            if name.endswith(key) and not name.startswith("thumb"):
                q[i] = val
    q[HAND_JOINTS.index("thumb_CMC_FE")] = 1.3
    q[HAND_JOINTS.index("thumb_MCP_FE")] = 0.6
    q[HAND_JOINTS.index("thumb_IP")] = 0.6
    return amount * q


class StackCupScript:
    """Two scripted phases; the second is planned from where the first left the red cup in the hand.

    ``grasp_phase()`` returns the trajectory to the lifted grasp; after running it, ``place_phase()``
    measures the cup's offset from the wrist and returns the trajectory that lowers it into the blue cup.
    """

    def __init__(self, rig: SimRig):
        self.rig = rig
        self.model, self.data = rig.model, rig.data
        self.nest = rig.task.cup.nest_height() if rig.task is not None else 0.03  # type: ignore[attr-defined]

    def _cup(self, name: str) -> np.ndarray:
        return self.data.xpos[self.model.body(name).id].copy()

    def _solve(self, p_wrist: np.ndarray, q_from: np.ndarray, hand: float) -> np.ndarray:
        res = solve_wrist_pose(self.model, q_from, "right", p_wrist, R_GRASP)
        if not res.converged:
            raise TaskSetupError(
                f"keyframe at {np.round(p_wrist, 3)} unreachable (error {res.position_error:.3f} m)"
            )
        out = res.q.copy()
        out[HAND_SLICES["right"]] = closed_hand(hand)
        return out

    @staticmethod
    def _wrist_beside(p_cup: np.ndarray, dx: float = 0.0, dz: float = 0.0) -> np.ndarray:
        return np.array(
            [p_cup[0] - PALM_TO_CUP_AXIS + dx, p_cup[1] + FINGER_REACH, p_cup[2] + GRASP_HEIGHT + dz]
        )

    def grasp_phase(self) -> JointTrajectory:
        q = self.rig.target
        red = self._cup(PICK)
        above = self._solve(self._wrist_beside(red, dx=-0.08, dz=0.10), q, 0.0)
        pre = self._solve(self._wrist_beside(red, dx=-0.07), above, 0.0)
        at = self._solve(self._wrist_beside(red), pre, 0.0)
        grip = at.copy()
        grip[HAND_SLICES["right"]] = closed_hand(1.0)
        lift = self._solve(self._wrist_beside(red, dz=0.13), grip, 1.0)
        return JointTrajectory.from_segments(
            q, [(1.5, above), (1.0, pre), (0.8, at), (0.8, grip), (1.2, lift)]
        )

    def place_phase(self) -> JointTrajectory:
        q = self.rig.target
        wrist = self._wrist()
        offset = self._cup(PICK) - wrist  # where the cup actually sits in the hand
        blue = self._cup(BASE)

        def wrist_for_cup_at(p_cup: np.ndarray) -> np.ndarray:
            return p_cup - offset

        over = self._solve(wrist_for_cup_at(blue + [0, 0, self.nest + 0.10]), q, 1.0)
        lower = self._solve(wrist_for_cup_at(blue + [0, 0, self.nest + 0.01]), over, 1.0)
        release = lower.copy()
        release[HAND_SLICES["right"]] = closed_hand(0.0)  # opened over 1 s: snapping open knocks the cups
        back = self._solve(wrist_for_cup_at(blue + [-0.06, 0, self.nest + 0.01]), release, 0.0)
        up = self._solve(wrist_for_cup_at(blue + [-0.08, 0, self.nest + 0.12]), back, 0.0)
        return JointTrajectory.from_segments(
            q, [(1.8, over), (1.4, lower), (1.0, release), (1.0, back), (0.8, up), (0.4, up)]
        )

    def _wrist(self) -> np.ndarray:
        from robots.mjcf_scene import wrist_site

        return self.data.site_xpos[self.model.site(wrist_site("right")).id].copy()


def play(rig: SimRig, trajectory: JointTrajectory, on_step=None) -> None:
    """Command ``trajectory`` at the rig's rate, calling ``on_step(rig, k)`` after each control step."""
    n = round(trajectory.duration * rig.fps)
    for k in range(n):
        rig.command(trajectory.at((k + 1) / rig.fps))
        rig.step()
        if on_step is not None:
            on_step(rig, k)
