"""IMRL integrator: runtime, backends, simulated world and CLI."""

import os

# Offscreen rendering on a machine without a display: EGL (Mesa) unless the user chose.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
