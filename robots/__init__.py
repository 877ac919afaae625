"""Robot descriptions, the 56-vector layout, the bimanual rig (MuJoCo ``SimRig``, hardware ``RealRig``)
behind the ``Rig`` interface, and simulated tasks. Also the toolkit's exception root, ``LimaError``.

This package is the leaf of the toolkit: it knows no operator, no recorder and no screen.
"""

import os as _os

# MuJoCo picks its OpenGL backend when it is first imported; headless machines need EGL. A user's own
# MUJOCO_GL (e.g. "glfw" on a desktop, "osmesa") wins.
if not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from robots.lazy_exports import lazy_exports

_PUBLIC = {
    "LimaError": "robots.errors",
    "ConfigError": "robots.errors",
    "CommandError": "robots.errors",
    "DeviceError": "robots.errors",
    "SafetyStopError": "robots.errors",
    "DIM": "robots.layout",
    "JointLimits": "robots.layout",
    "joint_limits": "robots.layout",
    "as_vector": "robots.layout",
    "Rig": "robots.rig",
    "Observation": "robots.rig",
    "CommandReport": "robots.rig",
    "TaskOutcome": "robots.rig",
    "SimRig": "robots.sim_rig",
    "SimRigConfig": "robots.sim_rig",
    "RealRig": "robots.real_rig",
    "open_rig": "robots.real_rig",
    "RigDescription": "robots.rig_description",
    "home_configuration": "robots.rig_description",
    "make_task": "robots.tasks",
    "task_names": "robots.tasks",
}
__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC)
