"""The MuJoCo simulator: houses, the world, scoring and its Zenoh service."""

import os

# MuJoCo picks its OpenGL backend at import time: headless EGL (Mesa's
# llvmpipe on a machine without a GPU) unless the user chose another.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
