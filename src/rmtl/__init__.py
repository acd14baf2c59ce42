"""rmtl: Reinforced Micro-task Learning.

RL for robot manipulation whose reward is a frozen vision-language model scoring rendered camera
views against one short prompt per micro-task (approach, align, grasp).

``import rmtl`` is cheap on purpose: torch, mujoco and open_clip are imported only by the modules
that need them (see ``rmtl.envs``, ``rmtl.vlm``, ``rmtl.train``).
"""

import os as _os

# MuJoCo picks its GL backend when it is first imported; headless EGL is the supported default
# (osmesa does not work as installed on the reference machines). A user's own choice wins.
if not _os.environ.get("MUJOCO_GL", "").strip():  # unset or empty ("MUJOCO_GL=")
    _os.environ["MUJOCO_GL"] = "egl"

from rmtl.errors import RmtlError  # noqa: E402

__version__ = "0.1.0"
__all__ = ["RmtlError", "__version__"]
