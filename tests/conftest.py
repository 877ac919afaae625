"""Shared fixtures. The vendor's official SharpaWave model is read from ``../shared/models/sharpa_wave``
(or ``$LIMA_SHARPA_WAVE_DIR``); it is never part of the repository."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def official_sharpa_dir() -> Path | None:
    env = os.environ.get("LIMA_SHARPA_WAVE_DIR")
    cand = Path(env) if env else REPO.parent / "shared" / "models" / "sharpa_wave"
    return cand if (cand / "right_sharpa_wave").is_dir() else None


@pytest.fixture(scope="session")
def sharpa_dir() -> Path:
    d = official_sharpa_dir()
    if d is None:
        pytest.skip("official SharpaWave model not found (set LIMA_SHARPA_WAVE_DIR)")
    return d


@pytest.fixture(scope="module")
def sim_rig():
    """One rendered SimRig (96 px cameras) per test module; reset before use."""
    from robots.sim_rig import SimRig

    rig = SimRig(image_size=(96, 96))
    yield rig
    rig.close()
