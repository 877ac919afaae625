"""robots.tasks.objects: the tapered cup's geometry."""

from __future__ import annotations

import numpy as np
import pytest

from robots.errors import ConfigError
from robots.tasks.objects import CupGeometry


@pytest.mark.parametrize("offset", [0.0, 0.003, 0.008])
def test_a_nested_copy_off_the_axis_touches_the_wall_at_its_nest_height(offset):
    cup = CupGeometry()
    h = cup.nest_height(offset)
    # at every height of the copy, the base's inner wall is exactly `offset` outside the copy's outer wall:
    # on the side the copy leans to the walls touch, and any lower they would overlap
    for z in np.linspace(0.0, cup.height - h, 5):
        assert cup.inner_radius_at(h + z) - cup.outer_radius_at(z) == pytest.approx(offset, abs=1e-12)
    lower = h - 0.001
    assert cup.inner_radius_at(lower) - cup.outer_radius_at(0.0) < offset
    assert cup.nest_height(offset) >= cup.nest_height() and cup.nest_height() > 0


def test_a_negative_nest_offset_is_refused():
    with pytest.raises(ConfigError, match="nest offset must be >= 0"):
        CupGeometry().nest_height(-0.001)
