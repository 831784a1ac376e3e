"""Offscreen rendering of the wrist and environment cameras (EGL on CPU by default).

``MUJOCO_GL`` is set to ``egl`` by ``imrl_ctrl`` before mujoco is imported, unless the user set
it. Shadows and multisampling are off in the scene (else CPU rendering is 10x slower).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

CAMERAS = ("wrist_cam", "env_cam")


class RenderError(RuntimeError):
    """Offscreen rendering is unavailable; the message says how to enable it."""


class Cameras:
    """Renders named cameras of a model at ``size`` x ``size`` pixels, RGB uint8 (H, W, 3).

    A renderer owns a GL context bound to the thread that created it: make one per thread.
    """

    def __init__(self, model: mujoco.MjModel, size: int) -> None:
        try:
            self._renderer = mujoco.Renderer(model, height=size, width=size)
        except Exception as err:  # mujoco raises plain Exceptions from the GL layer
            raise RenderError(
                f"cannot create an offscreen {size}x{size} renderer ({err}); on a headless machine install "
                "Mesa's EGL (Debian: libegl1 libgl1) and set MUJOCO_GL=egl, or run without images"
            ) from None
        self.size = size

    def render(self, data: mujoco.MjData, camera: str | mujoco.MjvCamera) -> NDArray[np.uint8]:
        self._renderer.update_scene(data, camera=camera)
        return np.asarray(self._renderer.render(), dtype=np.uint8).copy()

    def render_mask(
        self, data: mujoco.MjData, camera: str | mujoco.MjvCamera, geom_ids: NDArray[np.int64]
    ) -> NDArray[np.bool_]:
        """Ground-truth mask (H, W) bool: the pixels where one of ``geom_ids`` is the visible surface
        (MuJoCo's segmentation rendering; a transparent geom in front still counts as in front)."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._renderer.update_scene(data, camera=camera)
            seg = np.asarray(self._renderer.render())
        finally:
            self._renderer.disable_segmentation_rendering()
        return np.isin(seg[..., 0], geom_ids) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))

    def close(self) -> None:
        self._renderer.close()
