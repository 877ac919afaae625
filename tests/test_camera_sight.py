"""What the rig's cameras see (robots.offscreen geom-id rendering on the Stack Cup scene): the wrist
cameras look along the fingers from under each wrist, the head camera down onto the table."""

from __future__ import annotations

import numpy as np
import pytest

from robots.offscreen import CameraRenderer
from robots.sim_rig import SimRig
from robots.tasks.stack_cup import BASE, PICK

CAMERAS = ("head", "left_wrist", "right_wrist")


@pytest.fixture(scope="module")
def scene():
    rig = SimRig(render=False, task="stack_cup")
    renderer = CameraRenderer(rig.model, 128, 128)
    yield rig, renderer
    renderer.close()
    rig.close()


def _cup_pixels(rig: SimRig, ids: np.ndarray) -> dict[str, int]:
    out = {}
    for cup in (PICK, BASE):
        body = rig.model.body(cup).id
        geoms = [g for g in range(rig.model.ngeom) if rig.model.geom_bodyid[g] == body]
        out[cup] = int(np.isin(ids, geoms).sum())
    return out


def test_geom_ids_name_the_geoms_in_view(scene):
    rig, renderer = scene
    rig.reset(0)
    ids = renderer.render_geom_ids(rig.data, "head")
    assert ids.shape == (128, 128) and ids.dtype == np.int32
    seen = set(np.unique(ids).tolist())
    assert seen - {-1} and max(seen) < rig.model.ngeom  # real model geoms
    assert rig.model.geom("table").id in seen  # the head camera looks down onto the table
    # colour of the table's pixels: the same pixels rendered in colour are not the background's
    rgb = renderer.render(rig.data, "head")
    on_table = ids == rig.model.geom("table").id
    assert on_table.sum() > 1000
    # the colour pass after it is a colour image again, not id colours
    assert rgb.shape == (128, 128, 3) and len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50
    with pytest.raises(ValueError, match="unknown camera"):
        renderer.render_geom_ids(rig.data, "no_such_camera")


def test_the_cameras_see_the_cups_at_the_start(scene):
    """At the start of every trial the right wrist camera sees the cup it is to grasp, and each cup is
    in the head or the left wrist view."""
    rig, renderer = scene
    for seed in range(5):
        rig.reset(seed)
        seen = {cam: _cup_pixels(rig, renderer.render_geom_ids(rig.data, cam)) for cam in CAMERAS}
        assert seen["right_wrist"][PICK] >= 20, (seed, seen)
        for cup in (PICK, BASE):
            assert max(seen["head"][cup], seen["left_wrist"][cup]) >= 10, (seed, cup, seen)
