"""Frozen value types that cross module boundaries (backend -> executor -> policy -> safety).

Arrays are float64 numpy arrays, never mutated after construction (they are made read-only).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
UInt8Array = NDArray[np.uint8]

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)


def frozen_array(x: Any, shape: tuple[int, ...] | None = None, dtype: Any = np.float64) -> NDArray[Any]:
    """A read-only copy of ``x``; raises ValueError when ``shape`` is given and differs."""
    a = np.array(x, dtype=dtype, copy=True)
    if shape is not None and a.shape != shape:
        raise ValueError(f"expected shape {shape}, got {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class BackendInfo:
    """What a backend is: ``servo_period_s`` is the period at which it accepts setpoints [s]."""

    name: str
    dof: int
    joint_names: tuple[str, ...]
    servo_period_s: float


@dataclass(frozen=True)
class RobotState:
    """Measured state at time ``t`` [s] (backend clock).

    q: joint positions, shape (6,), [rad]; dq: joint velocities, shape (6,), [rad/s].
    """

    t: float
    q: FloatArray
    dq: FloatArray
    protective_stop: bool = False
    fault: str | None = None


@dataclass(frozen=True)
class Setpoint:
    """What the servo loop commands at time ``t`` [s].

    q: joint positions, shape (6,), [rad]; dq: velocities (6,) [rad/s]; ddq: accelerations (6,) [rad/s^2].
    """

    t: float
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray

    @staticmethod
    def hold(t: float, q: FloatArray) -> Setpoint:
        z = np.zeros(6)
        return Setpoint(t=t, q=frozen_array(q, (6,)), dq=frozen_array(z), ddq=frozen_array(z))


@dataclass(frozen=True)
class JointTarget:
    """A policy's output: go to ``q`` (shape (6,), [rad]); ``t_obs`` is the time [s] of the
    observation it was computed from (its age is measured against that). ``done`` says the
    policy has finished its scoop (the executor then holds and the episode is scored)."""

    t_obs: float
    q: FloatArray
    phase: str = ""
    done: bool = False


@dataclass(frozen=True)
class CameraModel:
    """A calibrated pinhole camera, as ROS's CameraInfo plus its tf: ``K`` (3, 3) intrinsics [px]
    and ``T_base_cam`` (4, 4), the camera's pose in the robot base frame [m], OpenCV axes (x right,
    y down, z along the optical axis). Pixel (row, col) has its centre at (col + 0.5, row + 0.5)."""

    K: FloatArray
    T_base_cam: FloatArray


@dataclass(frozen=True)
class Frames:
    """Camera frames: ``wrist`` shape (k, H, W, 3) uint8 (oldest first), ``env`` shape (H, W, 3) uint8,
    ``t`` shape (k,) [s], the time of each wrist frame. ``env_depth`` (H, W) float32 [m]: the
    environment camera's depth along its optical axis (an RGB-D camera; None where the camera has
    none), and ``env_camera`` its calibration (None where uncalibrated)."""

    wrist: UInt8Array
    env: UInt8Array
    t: FloatArray
    env_depth: FloatArray | None = None
    env_camera: CameraModel | None = None


@dataclass(frozen=True)
class Observation:
    """What a policy sees at time ``t`` [s].

    q: joint positions, shape (6,), [rad]; q_history: shape (k, 6), oldest first [rad].
    frames: camera frames, or None when the policy asked for none.
    privileged: simulator ground truth (only in sim; None on a real robot). A learned
    policy must not read it; the scripted demonstrator may.
    """

    t: float
    q: FloatArray
    dq: FloatArray
    q_history: FloatArray
    frames: Frames | None = None
    privileged: Any = field(default=None, compare=False)


class Policy(Protocol):
    name: str
    needs_frames: bool

    def reset(self, *, seed: int | None = None) -> None: ...

    def act(self, obs: Observation) -> JointTarget | None:
        """Pure compute: no I/O, no sleep. None: no target this period (the policy is silent)."""
        ...


class ObservationSource(Protocol):
    """Where observations come from: ``capture`` is cheap and runs in the servo loop; ``observe``
    (rendering, history) may run in the policy thread."""

    def capture(self) -> Any: ...

    def observe(self, snapshot: Any) -> Observation: ...

    def reset(self) -> None: ...
