"""Calibration profiles: the guided calibration from a recording, round trips and clear errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from retarget.calibration import Calibrator, robust_center
from retarget.operator_frame import GLOVE_ANGLE_NAMES
from retarget.profile import CalibrationProfile, ProfileError
from robots.rotations import rpy_to_matrix
from teleop.synthetic_operator import true_pose_angles, write_calibration_session, write_session
from workflows.retarget_cli import calibrator_from_recording

BIN = Path(sys.executable).parent
R_TRUE = rpy_to_matrix([0.1, -0.2, 0.6])


@pytest.fixture(scope="module")
def cal_recording(tmp_path_factory):
    return write_calibration_session(
        tmp_path_factory.mktemp("cal") / "cal.jsonl", R_rig_tracking=R_TRUE, seed=3
    )


def test_calibrate_cli_recovers_the_operator(cal_recording, tmp_path):
    out = tmp_path / "ann.json"
    cmd = [str(BIN / "lima-retarget"), "calibrate", "--recording", str(cal_recording)]
    res = subprocess.run(
        [*cmd, "--operator", "ann", "--out", str(out)], capture_output=True, text=True, check=False
    )
    assert res.returncode == 0, res.stderr
    assert "outlier samples rejected" in res.stdout
    p = CalibrationProfile.load(out)
    assert p.operator == "ann" and p.version == 1
    spread = [i for i, n in enumerate(GLOVE_ANGLE_NAMES) if "Spread" in n]
    stretch = [i for i in range(20) if i not in spread]
    for side in ("left", "right"):
        np.testing.assert_allclose(np.rad2deg(p.hands[side].open), true_pose_angles("flat"), atol=1.0)
        np.testing.assert_allclose(
            np.rad2deg(p.hands[side].closed[stretch]), true_pose_angles("fist")[stretch], atol=1.0
        )
        np.testing.assert_allclose(
            np.rad2deg(p.hands[side].closed[spread]), true_pose_angles("spread")[spread], atol=1.0
        )
    angle = np.arccos((np.trace(p.R_rig_tracking.T @ R_TRUE) - 1) / 2)
    assert np.rad2deg(angle) < 1.0, f"alignment off by {np.rad2deg(angle):.2f} deg"
    assert set(p.pinch_poses or {}) == {"index", "middle", "ring", "pinky"}


def test_outliers_are_rejected_not_averaged():
    rng = np.random.default_rng(0)
    x = rng.normal(10.0, 0.5, (200, 3))
    x[:10, 1] = 500.0
    center, rejected = robust_center(x)
    assert 10 <= rejected <= 16  # the 10 glitches, plus the odd honest sample beyond 3 MADs
    np.testing.assert_allclose(center, 10.0, atol=0.2)


def test_profile_round_trip(tmp_path):
    p = CalibrationProfile.default("bo")
    p.R_rig_tracking = R_TRUE
    p.pinch_poses = {"index": np.linspace(0, 1, 20)}
    back = CalibrationProfile.load(p.save(tmp_path / "bo.json"))
    np.testing.assert_allclose(back.R_rig_tracking, R_TRUE)
    np.testing.assert_allclose(back.hands["left"].closed, p.hands["left"].closed)
    np.testing.assert_allclose(back.pinch_poses["index"], p.pinch_poses["index"])  # type: ignore[index]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.pop("hands"), "missing field 'hands'"),
        (lambda d: d["hands"].pop("right"), "missing field 'hands.right'"),
        (lambda d: d["hands"]["left"].pop("closed"), "missing field 'hands.left.closed'"),
        (lambda d: d["hands"]["left"].__setitem__("open", [0.0] * 5), "hands.left"),
        (lambda d: d.__setitem__("version", 99), "field 'version' is 99"),
        (lambda d: d.__setitem__("R_rig_tracking", [[1, 0, 0], [0, 1, 0], [0, 0, 2]]), "rotation matrix"),
        (lambda d: d.__setitem__("motion_scale", 100), "motion_scale"),
    ],
)
def test_malformed_profiles_name_the_field(tmp_path, mutate, message):
    data = CalibrationProfile.default().to_json()
    mutate(data)
    path = tmp_path / "p.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ProfileError, match=message.replace("(", r"\(").replace(")", r"\)")):
        CalibrationProfile.load(path)


def test_missing_profile_and_degenerate_poses(tmp_path):
    with pytest.raises(ProfileError, match="does not exist"):
        CalibrationProfile.load(tmp_path / "nope.json")
    cal = Calibrator("x")
    flat = np.deg2rad(np.tile(true_pose_angles("flat"), (30, 1)))
    for pose in ("flat", "fist", "spread"):  # the operator never closed the hand
        cal.add(pose, "left", flat)
        cal.add(pose, "right", flat)
    with pytest.raises(ProfileError, match="degenerate"):
        cal.compute()
    with pytest.raises(ProfileError, match="pose 'flat' has 0 valid glove samples"):
        Calibrator("y").compute()


def test_recording_without_markers_is_rejected(tmp_path):
    rec = write_session(tmp_path / "s.jsonl", seconds=1.0)
    with pytest.raises(ProfileError, match="no samples for poses"):
        calibrator_from_recording(rec, "z")


def test_check_cli_reports_on_a_recording(tmp_path):
    rec = write_session(tmp_path / "s.jsonl", seconds=3.0)
    out = tmp_path / "report.json"
    res = subprocess.run(
        [str(BIN / "lima-retarget"), "check", str(rec), "--json", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert "range coverage" in res.stdout and "IK position residual" in res.stdout
    report = json.loads(out.read_text())
    assert report["frames"] >= 85 and len(report["coverage"]) == 56
    assert report["ik_position_error_m"]["max"] < 0.01
    bad = subprocess.run(
        [str(BIN / "lima-retarget"), "check", str(tmp_path / "missing.jsonl")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2 and "does not exist" in bad.stderr and "Traceback" not in bad.stderr


def test_check_cli_reads_the_operator_streams_of_an_episode_file(episodes_64, tmp_path):
    """An episode keeps every raw operator sample, so it can be checked like the recording it came from."""
    from workflows.retarget_cli import main as retarget_main

    episode = sorted(episodes_64.glob("episode_*.h5"))[0]
    out = tmp_path / "report.json"
    assert retarget_main(["check", str(episode), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["frames"] >= 40 and len(report["coverage"]) == 56
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    res = subprocess.run([str(BIN / "lima-retarget"), "check", str(junk)], capture_output=True, text=True,
                         check=False)  # fmt: skip
    assert res.returncode == 2 and str(junk) in res.stderr and "episode file (HDF5)" in res.stderr
    assert "Traceback" not in res.stderr
