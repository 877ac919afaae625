"""Rendering in worker processes gives the same images, byte for byte, as rendering in the caller; a dead
worker is an error, never a hang."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from robots.errors import ClosedError, ConfigError, RenderError
from robots.offscreen import CameraRenderer
from robots.render_pool import RenderPool
from robots.sim_rig import SimRig, SimRigConfig

SIZE = (96, 96)


def _moves(rig: SimRig, steps: int, seed: int = 0):
    """Commands that sweep every joint (so every camera, the wrist ones too, sees the scene change)."""
    rng = np.random.default_rng(seed)
    lo, hi = rig.limits.lower, rig.limits.upper
    goal = lo + (hi - lo) * rng.uniform(0.3, 0.7, size=lo.shape)
    for k in range(steps):
        yield rig.target + (goal - rig.target) * min(1.0, (k + 1) / steps)


def test_worker_images_are_the_callers_images_byte_for_byte_while_physics_runs_on():
    with SimRig(SimRigConfig(image_size=SIZE, render_workers=2)) as rig:
        reference = CameraRenderer(rig.model, *SIZE)
        try:
            pending, expected = [], []
            for target in _moves(rig, 12):
                obs = rig.observe()  # returns before its images are rendered
                expected.append({c: reference.render(rig.data, c) for c in rig.camera_names})
                pending.append(obs.images)
                rig.command(target)
                rig.step()  # the state moves on while the workers render the observed one
                if len(pending) == 2:  # both slots in flight, then read the older
                    images = pending.pop(0)
                    assert set(images) == set(rig.camera_names)
                    for cam in rig.camera_names:
                        assert np.array_equal(images[cam], expected[0][cam]), cam
                    expected.pop(0)
            differs = [
                not np.array_equal(a, b)
                for a, b in zip(expected[0].values(), pending[0].values(), strict=True)
            ]
            assert not any(differs)
        finally:
            reference.close()


def test_a_rig_with_render_workers_observes_what_one_without_does():
    with (
        SimRig(SimRigConfig(image_size=SIZE, render_workers=2)) as pooled,
        SimRig(SimRigConfig(image_size=SIZE)) as plain,
    ):
        for seed in (3, 4):
            a, b = pooled.reset(seed), plain.reset(seed)
            for t_a, t_b in zip(_moves(pooled, 6, seed), _moves(plain, 6, seed), strict=True):
                pooled.command(t_a), plain.command(t_b)
                pooled.step(), plain.step()
            a, b = pooled.observe(), plain.observe()
            assert np.array_equal(a.q, b.q)
            for cam in plain.camera_names:
                assert np.array_equal(a.images[cam], b.images[cam]), (seed, cam)


def test_a_dead_worker_is_an_error_not_a_hang():
    with SimRig(SimRigConfig(image_size=SIZE, render_workers=1)) as rig:
        rig.observe().images.resolve()
        pool = rig._render_pool
        os.kill(pool._procs[0].pid, signal.SIGKILL)
        pool._procs[0].wait(timeout=10)
        with pytest.raises(RenderError, match="render worker 0"):
            images = rig.observe().images
            images.resolve()


def test_a_closed_pool_refuses_and_frees_its_shared_memory():
    with SimRig(SimRigConfig(image_size=SIZE, render=False)) as rig:
        pool = RenderPool(rig.model, rig.camera_names, *SIZE, workers=1)
        names = [pool._state_shm.name, pool._image_shm.name]
        pool.render(rig.data)
        pool.close()
        for name in names:
            assert not os.path.exists(f"/dev/shm/{name}")
        with pytest.raises(ClosedError):
            pool.submit(rig.data)


def test_bad_pool_settings_are_named():
    with SimRig(SimRigConfig(image_size=SIZE, render=False)) as rig:
        with pytest.raises(ConfigError, match="unknown camera 'nope'"):
            RenderPool(rig.model, ("nope",), *SIZE)
        with pytest.raises(ConfigError, match="workers and slots"):
            RenderPool(rig.model, rig.camera_names, *SIZE, workers=0)
    with pytest.raises(ConfigError, match="render_workers"):
        SimRigConfig(render_workers=-1)


def test_a_script_without_a_main_guard_can_use_render_workers(tmp_path):
    """Workers are fresh interpreters running robots.render_pool, so nothing re-runs the caller's script
    (multiprocessing's spawn would, and a script with no main guard would hang or fail)."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        "from robots.sim_rig import SimRig, SimRigConfig\n"
        "with SimRig(SimRigConfig(image_size=(32, 32), render_workers=1)) as rig:\n"
        "    print(sorted(k for k, v in rig.observe().images.items() if v.shape == (32, 32, 3)))\n"
    )
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "['head', 'left_wrist', 'right_wrist']"
