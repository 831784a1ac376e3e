"""The limits the safety layer enforces: joint limits with margins, the Cartesian workspace, the
carry-zone tilt bound and the clearance margins.

Where the numbers come from (defaults in configs/safety/default.yaml):

* joint range +-360 deg and max speed 180 deg/s (base, shoulder, elbow) / 360 deg/s (wrists):
  UR3e technical specification (``UR3E_*`` below); the position margin 0.1 rad is MoveIt Servo's
  ``joint_limit_margin``;
* velocity, acceleration and jerk for feeding are this project's conservative choices, each a
  fraction of what the controller allows (see the YAML for the reasoning);
* clearance margins and the workspace follow ada_feeding (workspace walls, slow speed near a
  person) and Polymetis (0.05 m Cartesian margins), scaled to a spoon working inside a bowl.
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
    if a.shape != (6,) or not (np.isfinite(a)).all():
        raise ValueError(f"{name} must be 6 finite numbers, got {np.asarray(x).tolist()}")
    a = a.copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class JointLimits:
    """Limits per joint, each shape (6,): position [rad], velocity [rad/s], acceleration
    [rad/s^2] and jerk [rad/s^3], margins already applied."""

    position_min: FloatArray
    position_max: FloatArray
    velocity_max: FloatArray
    acceleration_max: FloatArray
    jerk_max: FloatArray

    @staticmethod
    def make(
        position_min: object,
        position_max: object,
        velocity_max: object,
        acceleration_max: object,
        jerk_max: object,
    ) -> JointLimits:
        lim = JointLimits(
            _vec(position_min, "position_min"),
            _vec(position_max, "position_max"),
            _vec(velocity_max, "velocity_max"),
            _vec(acceleration_max, "acceleration_max"),
            _vec(jerk_max, "jerk_max"),
        )
        if (lim.position_min >= lim.position_max).any():
            raise ValueError("every position_min must be below its position_max (is the position margin too large?)")
        for name in ("velocity_max", "acceleration_max", "jerk_max"):
            if (getattr(lim, name) <= 0).any():
                raise ValueError(f"{name} must be positive on every joint")
        return lim

    @staticmethod
    def from_hardware(
        position_min: object,
        position_max: object,
        velocity_max: object,
        *,
        position_margin_rad: float,
        velocity_scale: float,
        acceleration_max: object,
        jerk_max: object,
    ) -> JointLimits:
        """Hardware range and speed shrunk by a position margin [rad] and a velocity scale in (0, 1]."""
        if not 0.0 < velocity_scale <= 1.0:
            raise ValueError(f"velocity_scale must lie in (0, 1], got {velocity_scale}")
        if position_margin_rad < 0.0:
            raise ValueError(f"position_margin_rad must be >= 0, got {position_margin_rad}")
        return JointLimits.make(
            np.asarray(position_min, dtype=np.float64) + position_margin_rad,
            np.asarray(position_max, dtype=np.float64) - position_margin_rad,
            np.asarray(velocity_max, dtype=np.float64) * velocity_scale,
            acceleration_max,
            jerk_max,
        )

    @staticmethod
    def ur3e(
        position_margin_rad: float = 0.1,
        velocity_scale: float = 1.0,
        acceleration_max: float = 4.0,
        jerk_max: float = 50.0,
    ) -> JointLimits:
        """UR3e limits shrunk by a position margin [rad] and a velocity scale (<= 1)."""
        return JointLimits.from_hardware(
            -UR3E_POSITION_MAX_RAD,
            UR3E_POSITION_MAX_RAD,
            UR3E_VELOCITY_MAX_RAD_S,
            position_margin_rad=position_margin_rad,
            velocity_scale=velocity_scale,
            acceleration_max=np.full(6, acceleration_max),
            jerk_max=np.full(6, jerk_max),
        )

    def within_position(self, q: FloatArray, tol: float = 0.0) -> bool:
        return bool((q >= self.position_min - tol).all() and (q <= self.position_max + tol).all())

    def worst_braking_time_s(self) -> float:
        """Upper bound on the time [s] a jerk-limited stop takes from any state within the limits:
        per joint, shed the velocity at full deceleration plus ramp the acceleration from its
        limit through zero to the opposite limit and back (3 a / j)."""
        return float(np.max(self.velocity_max / self.acceleration_max + 3.0 * self.acceleration_max / self.jerk_max))


@dataclass(frozen=True)
class CartesianLimits:
    """Where the spoon may go, in the robot base frame [m].

    ``workspace_min_m`` / ``workspace_max_m`` (3,) bound the spoon tip; ``rim_z_m`` is the bowl
    rim plane and ``bowl_center_xy_m`` / ``bowl_radius_m`` its footprint (for the carry rule);
    ``carry_zone_height_m`` above the rim the tilt of a loaded spoon must stay within
    ``tilt_max_rad``; the clearance margins are spoon to bowl and table, and arm links to bowl
    and table.
    """

    workspace_min_m: FloatArray
    workspace_max_m: FloatArray
    rim_z_m: float
    bowl_center_xy_m: FloatArray
    bowl_radius_m: float
    carry_zone_height_m: float
    tilt_max_rad: float
    spoon_margin_m: float
    arm_margin_m: float

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.workspace_min_m), np.asarray(self.workspace_max_m)
        if lo.shape != (3,) or hi.shape != (3,) or (lo >= hi).any():
            raise ValueError("the workspace needs 3 minima each below its maximum [m]")
        if not 0.0 < self.tilt_max_rad < np.pi / 2:
            raise ValueError(f"tilt_max must lie in (0, 90) deg, got {np.rad2deg(self.tilt_max_rad):.1f}")
        for name in ("carry_zone_height_m", "spoon_margin_m", "arm_margin_m", "bowl_radius_m"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    def workspace_excess_m(self, p: FloatArray) -> float:
        """Signed distance [m] of the point p (3,) past the nearest face of the workspace box
        (per axis): positive outside, negative inside (minus the distance to the nearest face)."""
        return float(max(np.max(self.workspace_min_m - p), np.max(p - self.workspace_max_m)))

    def over_bowl(self, p: FloatArray) -> bool:
        """The point p (3,) is within the bowl's footprint (horizontal distance to its centre)."""
        return bool(np.hypot(p[0] - self.bowl_center_xy_m[0], p[1] - self.bowl_center_xy_m[1]) <= self.bowl_radius_m)
