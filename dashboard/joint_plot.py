"""Commanded against measured joints of a chosen limb, as viser uPlot charts.

One chart follows one joint (commanded and measured over time); a second shows the limb's largest
tracking error, so a lagging or blocked joint anywhere in the limb is seen without opening 22 plots.
The live view feeds a :class:`JointHistory`; the episode browser hands over a whole episode.
"""

from __future__ import annotations

import numpy as np
import viser
import viser.uplot as uplot

from robots.errors import ConfigError
from robots.layout import DIM, JOINT_NAMES, LEFT_ARM, LEFT_HAND, RIGHT_ARM, RIGHT_HAND

_LINEAR_X = {"x": uplot.Scale(time=False, auto=True)}  # seconds / steps, not dates

LIMBS = {"left arm": LEFT_ARM, "right arm": RIGHT_ARM, "left hand": LEFT_HAND, "right hand": RIGHT_HAND}


class JointHistory:
    """A fixed-size ring of (t, commanded, measured) samples."""

    def __init__(self, capacity: int):
        if capacity < 2:
            raise ConfigError(f"capacity must be >= 2, got {capacity}")
        self.t = np.zeros(capacity)
        self.cmd = np.full((capacity, DIM), np.nan)
        self.q = np.zeros((capacity, DIM))
        self.n = 0  # samples pushed in total

    def push(self, t_s: float, q: np.ndarray, cmd: np.ndarray | None) -> None:
        i = self.n % len(self.t)
        self.t[i], self.q[i] = t_s, q
        self.cmd[i] = np.nan if cmd is None else cmd
        self.n += 1

    def clear(self) -> None:
        self.n = 0

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Oldest-first copies of what the ring holds."""
        cap = len(self.t)
        if self.n <= cap:
            idx = np.arange(self.n)
        else:
            idx = (np.arange(cap) + self.n) % cap
        return self.t[idx], self.cmd[idx], self.q[idx]


class JointPlot:
    """Limb and joint pickers with the two charts; ``show`` redraws from arrays."""

    def __init__(self, server: viser.ViserServer, title: str = "joints"):
        gui = server.gui
        self.limb = gui.add_dropdown("limb", tuple(LIMBS), initial_value="right arm")
        self.joint = gui.add_dropdown("joint", self._names("right arm"))
        self.limb.on_update(lambda _: self._limb_changed())
        empty = (np.zeros(1), np.zeros(1), np.zeros(1))
        self.chart = gui.add_uplot(
            empty,
            (
                uplot.Series(label="t (s)"),
                uplot.Series(label="commanded", stroke="#e8590c", width=2),
                uplot.Series(label="measured", stroke="#1c7ed6", width=2),
            ),
            title=f"{title}: commanded vs measured (rad)",
            scales=_LINEAR_X,
            aspect=2.0,
        )
        self.error = gui.add_uplot(
            (np.zeros(1), np.zeros(1)),
            (uplot.Series(label="t (s)"), uplot.Series(label="max |cmd - q|", stroke="#c92a2a", width=2)),
            title="limb tracking error (rad)",
            scales=_LINEAR_X,
            aspect=3.0,
        )

    @staticmethod
    def _names(limb: str) -> tuple[str, ...]:
        return JOINT_NAMES[LIMBS[limb]]

    def _limb_changed(self) -> None:
        names = self._names(self.limb.value)
        self.joint.options = names
        self.joint.value = names[0]

    @property
    def index(self) -> int:
        return JOINT_NAMES.index(self.joint.value)

    def show(self, t: np.ndarray, cmd: np.ndarray, q: np.ndarray) -> None:
        if len(t) < 2:
            return
        j, limb = self.index, LIMBS[self.limb.value]
        t = np.asarray(t, dtype=float)
        self.chart.data = (t, cmd[:, j].astype(float), q[:, j].astype(float))
        err = np.abs(cmd[:, limb] - q[:, limb])
        err = np.where(np.isnan(err), 0.0, err).max(axis=1)
        self.error.data = (t, err)
