"""Per-thread priority: threads inherit it, the loop's renderer threads follow the loop."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import pytest

from teleop.thread_priority import set_thread_nice, start_thread_at_nice, thread_nice


def test_a_thread_started_at_a_niceness_passes_it_on():
    seen: dict[str, int] = {}

    def child():
        seen["child"] = thread_nice()
        grandchild = threading.Thread(target=lambda: seen.__setitem__("grandchild", thread_nice()))
        grandchild.start()
        grandchild.join()

    start_thread_at_nice(child, 10, "low").join()
    assert seen["child"] == max(10, thread_nice()) and seen["grandchild"] == seen["child"]
    assert thread_nice() != seen["child"] or thread_nice() >= 10  # the starter kept its own


def test_bad_niceness_is_refused_and_setting_its_own_again_is_allowed():
    with pytest.raises(ValueError, match="nice"):
        set_thread_nice(40)
    done, msg = set_thread_nice(thread_nice())
    assert done and "->" in msg


def test_the_loop_priority_reaches_the_renderers_threads():
    """Mesa starts its rasterizer threads with the first rig; set_loop_nice moves them with the loop."""
    code = (
        "import glob, json\n"
        "from robots.sim_rig import SimRig, SimRigConfig\n"
        "from teleop.thread_priority import set_loop_nice\n"
        "rig = SimRig(SimRigConfig(image_size=(32, 32))); rig.observe()\n"
        "done, msg = set_loop_nice(7)\n"
        "nices = []\n"
        "for t in glob.glob('/proc/self/task/*'):\n"
        "    if open(t + '/comm').read().startswith('llvmpipe'):\n"
        "        nices.append(int(open(t + '/stat').read().rsplit(')', 1)[1].split()[16]))\n"
        "rig.close()\n"
        "print(json.dumps([done, nices, msg]))\n"
    )
    out = subprocess.run(  # its own session: nothing it sets can leak into the one running the tests
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
        start_new_session=True,
    )  # fmt: skip
    done, nices, msg = json.loads(out.stdout.strip().splitlines()[-1])
    assert done and nices and all(n == 7 for n in nices), msg


def test_loop_priority_is_restored_after_the_block():
    """On a thread of its own (niceness is per thread): raised back only with the privilege (root)."""
    import os

    from teleop.thread_priority import loop_priority

    seen: dict = {}

    def body():
        before = thread_nice()
        with loop_priority(before + 2) as msg:
            seen["inside"], seen["msg"] = thread_nice() - before, msg
        seen["after"] = thread_nice() - before
        with loop_priority(None) as msg:
            seen["none"] = msg

    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert seen["inside"] == 2 and "->" in seen["msg"] and seen["none"] == "unchanged"
    if os.geteuid() == 0:
        assert seen["after"] == 0
