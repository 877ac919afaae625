"""Where the wrists are for given joint vectors: forward kinematics of the simulated rig's model.

Several readers need the wrist sites (the frame retargeting steers) of recorded or predicted 56-vectors
without a running simulation: the open-loop check measures chunk errors in centimetres there, and a
policy's object read-out is trained on where the objects are relative to the right wrist. One compiled
model, kinematics only (no dynamics, no contacts), so it is cheap to call on every frame of a dataset.
"""

from __future__ import annotations

import numpy as np

from robots.layout import JOINT_NAMES

__all__ = ["WristPositions"]


class WristPositions:
    """Wrist positions (the rig's wrist sites, world frame) of 56-vectors."""

    def __init__(self):
        import mujoco

        from robots.mjcf_scene import build_rig_spec, wrist_site

        self._mj = mujoco
        self.model = build_rig_spec().compile()
        self.data = mujoco.MjData(self.model)
        self.qadr = np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in JOINT_NAMES])
        self.site = {s: self.model.site(wrist_site(s)).id for s in ("left", "right")}

    def positions(self, qs: np.ndarray) -> dict[str, np.ndarray]:
        """(K, 56) joint vectors -> side -> (K, 3) wrist-site positions, m."""
        qs = np.asarray(qs, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != len(JOINT_NAMES):
            raise ValueError(f"joint vectors must be (K, {len(JOINT_NAMES)}), got {qs.shape}")
        out = {s: np.empty((len(qs), 3)) for s in self.site}
        for k, q in enumerate(qs):
            self.data.qpos[self.qadr] = q
            self._mj.mj_kinematics(self.model, self.data)
            for side, site in self.site.items():
                out[side][k] = self.data.site_xpos[site]
        return out
