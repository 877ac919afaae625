"""The dashboard in real headless Chromium (Debian's ``chromium`` driven by Playwright for Python).

The page loads and renders the rig; two tabs watch at once; clicking Start and Keep in the browser
records an episode file with the real ``lima-teleop record --dashboard`` on the simulated rig; the
episode scrubber moves the robot, in the server's scene and in the pixels. Screenshots are kept in
``test-artifacts/dashboard/``. Chromium comes from ``scripts/setup_env.sh`` (never ``playwright
install``); without it these tests fail, naming what is missing.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "test-artifacts" / "dashboard"
BIN = Path(sys.executable).parent
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
VIEWPORT = {"width": 1280, "height": 800}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def browser():
    exe = shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(exe).exists():
        pytest.fail("Debian's chromium is not installed: run scripts/setup_env.sh (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        yield b
        b.close()


def open_page(browser, url: str):
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(url)
    page.wait_for_selector("canvas", timeout=60_000)
    return page


def scene_pixels(page, name: str) -> np.ndarray:
    """A screenshot saved as an artifact; returns the 3D view's part (left of the control panel)."""
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path))
    img = np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)
    return img[150:, : int(VIEWPORT["width"] * 0.7)]


def wait_until(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.1)


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    from conftest import record_episodes

    return record_episodes(tmp_path_factory.mktemp("browser_eps"), episodes=1, seconds=1.0, image_size=64)


def test_the_page_renders_the_rig_in_two_tabs_and_the_scrubber_moves_the_robot(browser, episodes):
    from dashboard.config import DashboardConfig
    from dashboard.server import Dashboard

    d = Dashboard(DashboardConfig(port=free_port()), episodes=episodes, log=lambda _m: None)
    try:
        page = open_page(browser, d.url)
        second = open_page(browser, d.url)
        wait_until(lambda: len(d.server.get_clients()) == 2, 20, "two connected tabs")
        page.wait_for_timeout(1500)
        pixels = scene_pixels(page, "loaded")
        # rendered, not blank: many distinct colours and a spread of brightness where the rig stands
        assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200
        assert pixels.std() > 10
        second.close()

        page.get_by_role("tab", name="Episodes").click()
        page.get_by_role("combobox", name="episode", exact=True).click()
        name = d.episodes.pick.options[1]
        page.get_by_role("option", name=name).click()
        wait_until(lambda: d.episodes.frame_shown == 0, 20, "the episode's first frame")
        start_q = d.rig.last_q.copy()
        start_pos = d.rig.kin.body_pose("right_wrist_3_link")[0]
        start_nodes = np.array([h.wxyz for h in d.rig._handles])
        page.wait_for_timeout(1500)
        before = scene_pixels(page, "scrub_start")
        slider = page.get_by_role("slider").first
        slider.focus()
        slider.press("End")
        last = len(d.episodes.episode["t_ns"]) - 1
        wait_until(lambda: d.episodes.frame_shown == last, 20, "the scrubber at the last frame")
        page.wait_for_timeout(1500)
        after = scene_pixels(page, "scrub_end")
        np.testing.assert_allclose(d.rig.last_q, d.episodes.episode["state"][last])
        assert np.abs(d.rig.last_q - start_q).max() > 0.01
        assert np.linalg.norm(d.rig.kin.body_pose("right_wrist_3_link")[0] - start_pos) > 1e-3
        assert np.abs(np.array([h.wxyz for h in d.rig._handles]) - start_nodes).max() > 1e-3  # sent
        changed = (np.abs(after - before).max(axis=2) > 30).mean()
        assert changed > 0.002, changed  # the arm moved on screen
    finally:
        d.close()


def test_clicking_record_in_the_browser_writes_an_episode(browser, tmp_path):
    port = free_port()
    out = tmp_path / "recorded"
    cmd = [str(BIN / "lima-teleop"), "record", "--dashboard", "--port", str(port), "--episodes", "1",
           "--seconds", "1", "--image-size", "64", "--retarget-on", "sample", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = None
        deadline = time.monotonic() + 90
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            if "[dashboard] open" in line:
                url = line.split()[-1]
        assert url == f"http://127.0.0.1:{port}", url
        page = open_page(browser, url)
        page.get_by_role("tab", name="Record").click()
        assert not list(out.glob("episode_*.h5"))
        page.get_by_role("button", name="Start", exact=True).click()
        page.get_by_text("stopped after").wait_for(timeout=60_000)
        scene_pixels(page, "recorded")
        page.get_by_role("button", name="Keep", exact=True).click()
        rc = proc.wait(timeout=60)
        log = proc.stdout.read()
        assert rc == 0, log
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    files = list(out.glob("episode_*.h5"))
    assert len(files) == 1
    from recorder.episode_file import inspect_episode

    s = inspect_episode(files[0])
    assert s.status == "finished" or s.frames >= 25, s.format()
    assert 25 <= s.frames <= 31
