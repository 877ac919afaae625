"""Robot descriptions, the 56-vector layout, the bimanual rig (MuJoCo ``SimRig``) and simulated tasks.

This package is the leaf of the toolkit: it knows no operator, no recorder and no screen.
"""

import os as _os

# MuJoCo picks its OpenGL backend when it is first imported; headless machines need EGL. A user's own
# MUJOCO_GL (e.g. "glfw" on a desktop, "osmesa") wins.
if not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")
