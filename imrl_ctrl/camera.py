"""Cameras on a robot: the ``Camera`` protocol a frame source implements, and the wrist and
environment pair a learned policy's observations are built from.

A source is anything with ``name``, ``grab()`` and ``close()``: today ``imrl-ursim``'s frame
service (``imrl_ctrl/ursim/frames.py: UrsimCamera``); a RealSense source would wrap
``pyrealsense2``'s pipeline the same way (``grab`` = ``wait_for_frames`` and a copy of the colour
image, stamped with the host's monotonic clock at arrival).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.types import CameraModel, Frames, frozen_array

UInt8Array = NDArray[np.uint8]


class CameraError(RuntimeError):
    """A camera gave no usable frame (gone, refused, too old); the message names it."""


@dataclass(frozen=True)
class CameraFrame:
    """One colour image ``rgb`` (H, W, 3) uint8, taken at ``t_host`` [s] on this host's
    monotonic clock (``time.monotonic``); an RGB-D camera adds ``depth`` (H, W) float32 [m] along
    its optical axis, aligned to the colour image, and its calibration ``camera``."""

    t_host: float
    rgb: UInt8Array
    depth: NDArray[np.float32] | None = None
    camera: CameraModel | None = None


class Camera(Protocol):
    name: str

    def grab(self) -> CameraFrame:
        """The newest frame (blocking at most the source's timeout); raises CameraError."""
        ...

    def close(self) -> None: ...


class FrameHistory:
    """The last ``k`` wrist frames with their times (oldest first; the first is repeated until k
    were seen) and the newest environment frame, as a policy's ``Frames``: what both the
    simulator's observer and a robot's cameras hand on."""

    def __init__(self, k: int) -> None:
        if k < 1:
            raise ValueError(f"frame history k must be >= 1, got {k}")
        self.k = k
        self._wrist: list[UInt8Array] = []
        self._t: list[float] = []

    def clear(self) -> None:
        self._wrist.clear()
        self._t.clear()

    def push(
        self,
        wrist: UInt8Array,
        env: UInt8Array,
        t: float,
        env_depth: NDArray[np.float32] | None = None,
        env_camera: CameraModel | None = None,
    ) -> Frames:
        self._wrist = [*self._wrist, wrist][-self.k :]
        self._t = [*self._t, t][-self.k :]
        pad = self.k - len(self._wrist)
        return Frames(
            wrist=frozen_array(np.stack([self._wrist[0]] * pad + self._wrist), dtype=np.uint8),
            env=frozen_array(env, dtype=np.uint8),
            t=frozen_array([self._t[0]] * pad + self._t),
            env_depth=None if env_depth is None else frozen_array(env_depth, dtype=np.float32),
            env_camera=env_camera,
        )


class CameraPair:
    """The wrist (eye-in-hand) and the environment camera of one robot, as a policy sees them:
    the last ``k`` wrist frames and the newest environment frame. A frame older than
    ``max_age_s`` is an error, not an observation: a frozen camera must not steer the arm."""

    def __init__(self, wrist: Camera, env: Camera, *, k: int = 1, max_age_s: float = 0.3) -> None:
        if max_age_s <= 0:
            raise ValueError(f"max_age_s must be > 0, got {max_age_s}")
        self.wrist, self.env, self.max_age_s = wrist, env, max_age_s
        self.history = FrameHistory(k)
        #: per grab: (wrist age, env age) [s] when it was taken
        self.ages_s: list[tuple[float, float]] = []
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="env-camera")

    def reset(self) -> None:
        self.history.clear()

    def frames(self, t: float) -> Frames:
        """Grab both cameras now; ``t`` [s] is the observation's time, stamped on the wrist frame."""
        env_future = self._pool.submit(self.env.grab)  # both cameras at once: the older frame is the wrist's
        wrist, env = self.wrist.grab(), env_future.result()
        now = time.monotonic()
        ages = (now - wrist.t_host, now - env.t_host)
        for cam, age in zip((self.wrist, self.env), ages, strict=True):
            if age > self.max_age_s:
                raise CameraError(f"the {cam.name} camera's newest frame is {age:.3f} s old (limit {self.max_age_s} s)")
        self.ages_s.append(ages)
        return self.history.push(wrist.rgb, env.rgb, t, env_depth=env.depth, env_camera=env.camera)

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        for cam in (self.wrist, self.env):
            cam.close()
