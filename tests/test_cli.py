"""The console scripts exist, answer --help, and the README's main job runs (quick mode)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

BIN = Path(sys.executable).parent


@pytest.mark.parametrize("script", ["lima", "lima-teleop", "lima-retarget"])
def test_console_scripts_answer_help(script):
    exe = shutil.which(script, path=str(BIN))
    assert exe, f"{script} is not installed next to {sys.executable}"
    res = subprocess.run([exe, "--help"], capture_output=True, text=True, check=False)
    assert res.returncode == 0 and "usage:" in res.stdout


def test_unimplemented_commands_say_so():
    res = subprocess.run([str(BIN / "lima"), "eval"], capture_output=True, text=True, check=False)
    assert res.returncode == 2 and "not implemented yet" in res.stderr


def test_lima_demo_quick_writes_montage_and_summary(tmp_path):
    res = subprocess.run(
        [str(BIN / "lima"), "demo", "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["control_steps"] > 100 and set(summary["stages"]) == {"grasp_cup", "stack_cup"}
    img = Image.open(tmp_path / "montage.png")
    assert img.size == (3 * 96, 4 * (96 + 14))
