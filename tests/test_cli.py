"""The console scripts exist, answer --help, and the README's main job runs (quick mode)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

BIN = Path(sys.executable).parent


@pytest.mark.parametrize("script", ["lima", "lima-teleop", "lima-retarget"])
def test_console_scripts_answer_help(script):
    exe = shutil.which(script, path=str(BIN))
    assert exe, f"{script} is not installed next to {sys.executable}"
    res = subprocess.run([exe, "--help"], capture_output=True, text=True, check=False)
    assert res.returncode == 0 and "usage:" in res.stdout


def test_lima_eval_without_policy_names_the_missing_option():
    res = subprocess.run([str(BIN / "lima"), "eval"], capture_output=True, text=True, check=False)
    assert res.returncode == 2 and "--policy" in res.stderr


def test_lima_eval_rejects_an_unknown_policy(tmp_path):
    res = subprocess.run(
        [str(BIN / "lima"), "eval", "--policy", str(tmp_path / "nothing"), "--trials", "1"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 2 and "lima train run folder" in res.stderr


def test_an_unknown_disturbance_preset_is_refused_by_name_before_anything_runs(tmp_path):
    for cmd in (
        [str(BIN / "lima"), "eval", "--policy", "scripted", "--trials", "1", "--disturbances", "shaky",
         "--out", str(tmp_path / "eval")],
        [str(BIN / "lima-teleop"), "record", "--rig", "sim", "--operator", "scripted", "--episodes", "1",
         "--auto", "--disturbances", "shaky", "--out", str(tmp_path / "rec")],
    ):  # fmt: skip
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert res.returncode == 2 and "unknown disturbances 'shaky'" in res.stderr, res.stderr
        assert "human-loose" in res.stderr  # the names it knows
    assert not (tmp_path / "eval").exists() and not (tmp_path / "rec").exists()


def test_lima_demo_quick_runs_every_stage_and_writes_its_report(tmp_path):
    res = subprocess.run(
        [str(BIN / "lima"), "demo", "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["episodes"] == 2 and summary["train_steps"] >= 1
    assert np.isfinite(summary["final_loss"]) and summary["amortized_inference_ms"] > 0
    assert set(summary["stage_seconds"]) == {"record", "train", "eval", "report"}
    assert len(list((tmp_path / "episodes").glob("episode_*.h5"))) == 2
    assert (tmp_path / "run" / "loss_curves.png").is_file()
    report = json.loads((tmp_path / "eval" / "report.json").read_text())
    assert report["summary"]["trials"] == 1 and set(report["stages"]) == {"grasp_cup", "stack_cup"}
    md = (tmp_path / "report.md").read_text()
    assert "| Method | SR | PSR | Time (ms) |" in md and "P1 grasp_cup" in md
    img = Image.open(tmp_path / "rollout_montage.png")
    assert img.size[0] == 2 * 64 and img.size[1] >= 2 * 64  # head | right wrist, several time samples
    assert Image.open(tmp_path / "stage_rates.png").size[0] > 100
    # beside it, the policy shipped for the task, on the same seed, rolled out as its card says
    assert summary["shipped_policy"].endswith("policies/stack_cup"), summary
    shipped = json.loads((tmp_path / "eval_shipped" / "report.json").read_text())
    assert shipped["summary"]["trials"] == 1 and shipped["trials"][0]["seed"] == report["trials"][0]["seed"]
    card = json.loads((Path(summary["shipped_policy"]) / "policy.json").read_text())
    assert shipped["config"]["ensemble"] == card["ensemble"]
    assert shipped["config"]["execute_steps"] == card["execute_steps"]
    assert "The policy shipped for stack_cup" in md
