"""A per-joint tracking filter: from the current setpoint toward a moving goal under velocity
and acceleration limits, never overshooting a goal it can reach (it brakes in time).

The goal is a first-order hold of the policy's targets: it moves linearly from the previous
target to the new one over one policy period. This is the minimal time parameterization of
the executor; the Ruckig stage of the safety layer replaces it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from safety.limits import JointLimits

FloatArray = NDArray[np.float64]


class TrackingFilter:
    """State: setpoint q (6,) [rad] and dq (6,) [rad/s]; ``step`` advances it by ``dt`` [s]."""

    def __init__(self, limits: JointLimits, q0: FloatArray, dt: float) -> None:
        self.limits = limits
        self.dt = dt
        self.q = np.array(q0, dtype=np.float64)
        self.dq = np.zeros(6)
        self.ddq = np.zeros(6)

    def reset(self, q: FloatArray) -> None:
        self.q = np.array(q, dtype=np.float64)
        self.dq = np.zeros(6)
        self.ddq = np.zeros(6)

    def step(self, goal: FloatArray, goal_velocity: FloatArray) -> None:
        """Move toward ``goal`` (6,) [rad] that itself moves at ``goal_velocity`` (6,) [rad/s]."""
        vmax, amax, dt = self.limits.velocity_max, self.limits.acceleration_max, self.dt
        err = goal - self.q
        # the fastest speed from which we can still stop at the goal: v^2 = 2 a |d|
        v_brake = np.sqrt(2.0 * amax * np.abs(err)) * np.sign(err)
        v_des = np.clip(goal_velocity + v_brake, -vmax, vmax)
        # never faster than would land exactly on the goal this step
        v_des = np.where(np.abs(v_des * dt) > np.abs(err) + np.abs(goal_velocity) * dt, err / dt + goal_velocity, v_des)
        dv = np.clip(v_des - self.dq, -amax * dt, amax * dt)
        new_dq = np.clip(self.dq + dv, -vmax, vmax)
        self.ddq = (new_dq - self.dq) / dt
        self.q = self.q + 0.5 * (self.dq + new_dq) * dt
        self.dq = new_dq
