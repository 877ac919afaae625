"""Write the rig's descriptions to files other tools can load.

- ``rig.xml``: the whole simulated rig as MJCF (with a task's objects when asked), meshes by absolute path;
- ``<side>_ur5_sharpa_wave.urdf``: each arm with its hand (28 joints), for Pinocchio, PlaCo and ROS;
- ``<side>_sharpa_wave.urdf``: each hand alone (22 joints), rooted at its flange.
"""

from __future__ import annotations

from pathlib import Path

from robots.mjcf_scene import build_rig_spec
from robots.rig_description import RigDescription
from robots.sharpa_wave import SIDES, sharpa_wave_hand
from robots.tasks import make_task
from robots.urdf_io import write_urdf


def export_rig(
    out_dir: str | Path, description: RigDescription | None = None, task: str | None = None
) -> list[Path]:
    """Write the MJCF and URDF files into ``out_dir``; returns the written paths."""
    desc = description or RigDescription()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = build_rig_spec(desc)
    if task:
        make_task(task).build(spec)
    spec.compile()  # fail here, not in the user's tool, if the scene is broken
    written = [out / "rig.xml"]
    written[0].write_text(spec.to_xml())
    for side in SIDES:
        written.append(write_urdf(desc.arm_hand_tree(side), out / f"{side}_ur5_sharpa_wave.urdf"))
        written.append(
            write_urdf(sharpa_wave_hand(side, desc.hand_model_dir), out / f"{side}_sharpa_wave.urdf")
        )
    return written
