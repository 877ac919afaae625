"""The C++ Manus bridge (bridges/manus): compiled here with CMake against the stub SDK header, run
against the stub SDK's synthetic ergonomics stream, its datagrams decoded by the Python receiver."""

import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from teleop.manus_receiver import ManusGloveReceiver
from teleop.operator_state import OperatorState

SRC = Path(__file__).parents[1] / "bridges" / "manus"


@pytest.fixture(scope="module")
def bridge(tmp_path_factory) -> Path:
    for tool in ("cmake", "g++"):
        if shutil.which(tool) is None:  # the setup script installs both; a missing one is a failure
            pytest.fail(f"{tool} is not installed: the Manus bridge cannot be built (scripts/setup_env.sh)")
    build = tmp_path_factory.mktemp("manus_build")
    for cmd in (["cmake", "-S", str(SRC), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"],
                ["cmake", "--build", str(build), "-j", "2"]):  # fmt: skip
        r = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    exe = build / "lima_manus_bridge"
    assert exe.is_file()
    return exe


def test_bridge_datagrams_decode_in_the_receiver(bridge):
    state = OperatorState()
    seen: dict[str, list[np.ndarray]] = {"glove_left": [], "glove_right": []}
    state.add_listener(
        lambda stream, t, value, valid: seen[stream].append(np.array(value)) if valid else None
    )
    with ManusGloveReceiver(state, "127.0.0.1", 0) as rx:
        r = subprocess.run([str(bridge), "--to", f"127.0.0.1:{rx.port}", "--samples", "60"],
                           capture_output=True, text=True, timeout=20, check=False)  # fmt: skip
        assert r.returncode == 0, r.stderr
        end = time.monotonic() + 2.0  # the last datagrams may still be on their way
        while rx.counts["received"] < 60 and time.monotonic() < end:
            time.sleep(0.02)
    assert rx.counts == {"received": 60, "malformed": 0, "dropped": 0, "out_of_order": 0}
    assert "sent 60 datagrams" in r.stderr
    assert len(seen["glove_left"]) == len(seen["glove_right"]) == 30  # the sides told apart
    j = np.arange(1, 21)
    for k, (left, right) in enumerate(zip(seen["glove_left"], seen["glove_right"], strict=True)):
        # the stub's sample k: angle j = (j + 1) + 0.5 k degrees, left positive and right negative
        np.testing.assert_allclose(np.rad2deg(left), j + 0.5 * k, rtol=1e-6)
        np.testing.assert_allclose(np.rad2deg(right), -(j + 0.5 * k), rtol=1e-6)


def test_bridge_refuses_bad_options(bridge):
    for args, why in ((["--to", "nowhere"], "HOST:PORT"), (["--to", "127.0.0.1:0"], "1..65535"),
                      (["--left-glove-id", "3", "--right-glove-id", "3"], "the same"),
                      (["--frobnicate"], "unknown option")):  # fmt: skip
        r = subprocess.run([str(bridge), *args], capture_output=True, text=True, timeout=10, check=False)
        assert r.returncode == 2 and why in r.stderr, (args, r.stderr)
