"""UR3e joint limits with margins.

Sources: UR3e technical specification (joint range +-360 deg, max speed 180 deg/s for base,
shoulder and elbow, 360 deg/s for the wrists); the position margin is MoveIt Servo's
``joint_limit_margin`` of 0.1 rad. Acceleration is a conservative value for feeding
(well below the controller's), documented in configs/safety/default.yaml.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

UR3E_POSITION_MAX_RAD = np.full(6, 2.0 * np.pi)
UR3E_VELOCITY_MAX_RAD_S = np.deg2rad([180.0, 180.0, 180.0, 360.0, 360.0, 360.0])


def _vec(x: object, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 6 finite numbers, got {a.tolist()}")
    a = a.copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class JointLimits:
    """Limits per joint, each shape (6,): position [rad], velocity [rad/s], acceleration [rad/s^2]."""

    position_min: FloatArray
    position_max: FloatArray
    velocity_max: FloatArray
    acceleration_max: FloatArray

    @staticmethod
    def make(position_min: object, position_max: object, velocity_max: object, acceleration_max: object) -> JointLimits:
        lim = JointLimits(
            _vec(position_min, "position_min"),
            _vec(position_max, "position_max"),
            _vec(velocity_max, "velocity_max"),
            _vec(acceleration_max, "acceleration_max"),
        )
        if np.any(lim.position_min >= lim.position_max):
            raise ValueError("every position_min must be below its position_max")
        if np.any(lim.velocity_max <= 0) or np.any(lim.acceleration_max <= 0):
            raise ValueError("velocity and acceleration limits must be positive")
        return lim

    @staticmethod
    def ur3e(
        position_margin_rad: float = 0.1, velocity_scale: float = 1.0, acceleration_max: float = 4.0
    ) -> JointLimits:
        """UR3e limits shrunk by a position margin [rad] and a velocity scale (<= 1)."""
        if not 0.0 < velocity_scale <= 1.0:
            raise ValueError(f"velocity_scale must lie in (0, 1], got {velocity_scale}")
        return JointLimits.make(
            -UR3E_POSITION_MAX_RAD + position_margin_rad,
            UR3E_POSITION_MAX_RAD - position_margin_rad,
            UR3E_VELOCITY_MAX_RAD_S * velocity_scale,
            np.full(6, acceleration_max),
        )

    def within_position(self, q: FloatArray, tol: float = 0.0) -> bool:
        return bool(np.all(q >= self.position_min - tol) and np.all(q <= self.position_max + tol))
