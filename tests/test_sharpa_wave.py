"""The generated SharpaWave hand against the vendor's official URDF (Pinocchio forward kinematics)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robots.errors import DescriptionError
from robots.rig_description import RigDescription
from robots.sharpa_wave import (
    FINGERS,
    SIDES,
    fingertip_links,
    generated_hand,
    hand_joint_names,
    joint_dynamics,
    official_hand,
    root_link,
)
from robots.urdf_io import urdf_string


def _official_model(sharpa_dir, side):
    path = sharpa_dir / f"{side}_sharpa_wave" / f"{side}_sharpa_wave_with_flange.urdf"
    return pin.buildModelFromUrdf(str(path))


def _fingertips(model: pin.Model, q_by_name: dict[str, float], side: str) -> np.ndarray:
    data = model.createData()
    q = pin.neutral(model)
    for name, val in q_by_name.items():
        q[model.idx_qs[model.getJointId(name)]] = val
    pin.framesForwardKinematics(model, data, q)
    root = data.oMf[model.getFrameId(root_link(side))]
    return np.stack(
        [(root.inverse() * data.oMf[model.getFrameId(f)]).translation for f in fingertip_links(side)]
    )


@pytest.mark.parametrize("side", SIDES)
def test_generated_fingertips_match_official_urdf(sharpa_dir, side):
    official = _official_model(sharpa_dir, side)
    generated = pin.buildModelFromXML(urdf_string(generated_hand(side)))
    rng = np.random.default_rng(7)
    names = hand_joint_names(side)
    lo = np.array([official.lowerPositionLimit[official.idx_qs[official.getJointId(n)]] for n in names])
    hi = np.array([official.upperPositionLimit[official.idx_qs[official.getJointId(n)]] for n in names])
    worst = 0.0
    for _ in range(200):
        q = dict(zip(names, rng.uniform(lo, hi), strict=True))
        err = np.linalg.norm(_fingertips(official, q, side) - _fingertips(generated, q, side), axis=1)
        worst = max(worst, float(err.max()))
    assert worst < 1e-3, f"{side}: worst fingertip error {worst * 1000:.3f} mm over 200 configurations"


@pytest.mark.parametrize("side", SIDES)
def test_joint_names_axes_and_ranges_equal_official(sharpa_dir, side):
    official = {j.name: j for j in official_hand(side, sharpa_dir).joints}
    generated = {j.name: j for j in generated_hand(side).joints}
    for name in hand_joint_names(side):
        o, g = official[name], generated[name]
        assert (g.lower, g.upper) == (o.lower, o.upper), name
        assert g.axis == o.axis and g.xyz == o.xyz and g.rpy == o.rpy, name
    assert sorted(generated_hand(side).actuated_joint_names) == sorted(hand_joint_names(side))


@pytest.mark.parametrize("side", SIDES)
def test_generated_hand_uses_only_simple_shapes(side):
    shapes = [s for link in generated_hand(side).links.values() for s in link.collisions]
    assert shapes, "the generated hand has collision shapes"
    assert {s.kind for s in shapes} <= {"box", "capsule"}


def test_official_hand_path_errors_name_the_problem(tmp_path):
    with pytest.raises(DescriptionError, match=r"right_sharpa_wave_with_flange\.urdf"):
        official_hand("right", tmp_path)
    with pytest.raises(DescriptionError, match="'left' or 'right'"):
        generated_hand("middle")  # type: ignore[arg-type]
    with pytest.raises(DescriptionError, match="is not a folder"):
        RigDescription(hand_model_dir=tmp_path / "missing")


def test_joint_dynamics_cover_every_joint():
    for side in SIDES:
        for name in hand_joint_names(side):
            armature, friction, damping, kp = joint_dynamics(name)
            assert armature > 0 and friction > 0 and damping > 0 and kp > 0
    with pytest.raises(DescriptionError):
        joint_dynamics("right_elbow")
    assert len(FINGERS) == 5
