"""Each package's ``__all__`` names its public surface, and every name in it resolves (lazily: importing
a package does not import its heavy modules until a name is used)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

PACKAGES = ["robots", "retarget", "recorder", "lima", "teleop", "dashboard", "workflows"]


@pytest.mark.parametrize("name", PACKAGES)
def test_every_public_name_resolves(name):
    package = importlib.import_module(name)
    assert package.__all__, f"{name} names no public surface"
    for public in package.__all__:
        assert getattr(package, public) is not None, f"{name}.{public}"
    assert sorted(dir(package)) == sorted(package.__all__)
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        _ = package.nothing_here


def test_importing_a_package_loads_none_of_its_heavy_modules():
    code = "import sys, lima, robots; print('torch' in sys.modules, 'mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"], out
