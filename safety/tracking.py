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

    def step(self, goal: FloatArray, goal_velocity: FloatArray, final: FloatArray | None = None) -> None:
        """Move toward ``goal`` (6,) [rad] that itself moves at ``goal_velocity`` (6,) [rad/s]
        and will come to rest at ``final`` (6,) [rad] (default: the goal): never faster than the
        speed from which the filter can still stop there.

        Integration is semi-implicit (q += dq_new * dt), the same model the braking bound assumes,
        so a reachable static goal is approached without overshoot and met exactly.
        """
        vmax, amax, dt = self.limits.velocity_max, self.limits.acceleration_max, self.dt
        err = goal - self.q
        # the fastest speed v from which we can still stop at the goal after moving at v for this
        # step: v dt + v^2 / (2 a) <= |d|  =>  v = -a dt + sqrt((a dt)^2 + 2 a |d|)
        adt = amax * dt
        v_brake = (-adt + np.sqrt(adt * adt + 2.0 * amax * np.abs(err))) * np.sign(err)
        v_des = np.clip(goal_velocity + v_brake, -vmax, vmax)
        if final is not None:
            ef = final - self.q
            v_stop = -adt + np.sqrt(adt * adt + 2.0 * amax * np.abs(ef))
            toward = np.sign(v_des) * np.sign(ef) > 0.0
            v_des = np.where(toward, np.sign(v_des) * np.minimum(np.abs(v_des), v_stop), v_des)
        dv = np.clip(v_des - self.dq, -adt, adt)
        new_dq = np.clip(self.dq + dv, -vmax, vmax)
        new_q = self.q + new_dq * dt
        # within one step of the goal at a speed it can shed in one step: land on it exactly
        land = (
            (np.abs(err) <= np.abs(new_dq) * dt + 1e-12)
            & (np.abs(goal_velocity - self.dq) <= adt)
            & (np.abs(goal_velocity) <= vmax)
        )
        new_q = np.where(land, goal, new_q)
        new_dq = np.where(land, goal_velocity, new_dq)
        self.ddq = (new_dq - self.dq) / dt
        self.q = new_q
        self.dq = new_dq
