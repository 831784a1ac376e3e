"""Offscreen rendering of the wrist and environment cameras (EGL on CPU by default).

``MUJOCO_GL`` is set to ``egl`` by ``imrl_ctrl`` before mujoco is imported, unless the user set
it. Shadows and multisampling are off in the scene (else CPU rendering is 10x slower).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.types import CameraModel, frozen_array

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

    def render_depth(self, data: mujoco.MjData, camera: str | mujoco.MjvCamera) -> NDArray[np.float32]:
        """Depth (H, W) float32 [m] along the camera's optical axis, as an RGB-D camera gives it."""
        self._renderer.enable_depth_rendering()
        try:
            self._renderer.update_scene(data, camera=camera)
            depth = np.asarray(self._renderer.render(), dtype=np.float32).copy()
        finally:
            self._renderer.disable_depth_rendering()
        return depth

    def close(self) -> None:
        self._renderer.close()


def camera_model(model: mujoco.MjModel, data: mujoco.MjData, camera: str, size: int) -> CameraModel:
    """The calibration of a named camera rendered at ``size`` x ``size`` px: intrinsics from its
    vertical field of view, pose from ``data`` (after mj_forward), in OpenCV axes."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cid < 0:
        raise ValueError(f"the model has no camera {camera!r}")
    f = 0.5 * size / np.tan(0.5 * np.deg2rad(float(model.cam_fovy[cid])))
    K = np.array([[f, 0.0, 0.5 * size], [0.0, f, 0.5 * size], [0.0, 0.0, 1.0]])
    R_mj = data.cam_xmat[cid].reshape(3, 3)  # columns: x right, y up, z backward (OpenGL)
    T = np.eye(4)
    T[:3, :3] = R_mj @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = data.cam_xpos[cid]
    return CameraModel(K=frozen_array(K, (3, 3)), T_base_cam=frozen_array(T, (4, 4)))
