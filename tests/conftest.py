import os

os.environ.setdefault("MUJOCO_GL", "egl")

import rmtl  # noqa: E402,F401  (sets the GL backend before mujoco is imported)
