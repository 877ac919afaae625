"""Shared fixtures. The vendor's official SharpaWave model is read from ``../shared/models/sharpa_wave``
(or ``$LIMA_SHARPA_WAVE_DIR``); it is never part of the repository."""

from __future__ import annotations

import os
import subprocess
import sys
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


def record_episodes(
    out: Path, *, episodes: int = 2, seconds: float = 1.5, image_size: int = 64, seed: int = 0
) -> Path:
    """Record scripted episodes on the simulated rig with the real CLI; returns ``out``."""
    exe = Path(sys.executable).parent / "lima-teleop"
    cmd = [str(exe), "record", "--episodes", str(episodes), "--seconds", str(seconds), "--out", str(out)]
    cmd += ["--image-size", str(image_size), "--seed", str(seed)]
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


@pytest.fixture(scope="session")
def episodes_128(tmp_path_factory) -> Path:
    """Two short recorded Stack Cup episodes at 128 px (the tiny preset's view size)."""
    return record_episodes(tmp_path_factory.mktemp("episodes_128"), image_size=128)


@pytest.fixture(scope="session")
def episodes_64(tmp_path_factory) -> Path:
    """Two short recorded Stack Cup episodes at 64 px."""
    return record_episodes(tmp_path_factory.mktemp("episodes_64"), image_size=64)
