"""Time parameterization with Ruckig (the only module that calls ruckig).

Two online generators share the setpoint state (q, dq, ddq) of the last committed servo tick:

* ``track``: Ruckig's position interface toward a moving reference (position and velocity), one
  step per servo tick, under the joint velocity, acceleration and jerk limits. Past the end
  of a trajectory Ruckig integrates the target velocity, so a reference moving at constant
  speed is followed at its speed once caught (each tick's time-optimal plan arrives a little
  early: the setpoint leads by ~1e-7 rad per tick until the reference turns).
* ``brake``: Ruckig's velocity interface to zero velocity and acceleration (a jerk-limited stop).

``braking_trajectory`` computes the whole stop from any state, for certification: a state is
only committed if the stop from it is safe, so the robot always has a certified way to rest.

Community-edition caveats (DESIGN.md): position limits are NOT enforced by Ruckig (the
certification checks them along the stop), and intermediate waypoints are never used (they call
a cloud service). ``Trajectory.position_extrema`` of a velocity-interface stop is wrong in 0.19.4
(it reported 0 as the minimum of a stop from 0.1 rad to 0.12 rad), so it is not used.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import ruckig
from numpy.typing import NDArray

from safety.limits import JointLimits

FloatArray = NDArray[np.float64]

_OK = (ruckig.Result.Working, ruckig.Result.Finished)
#: a setpoint this close to a static goal, this slow (and as little accelerating), has arrived
SNAP_RAD = 1e-12
#: the smallest share of its limits a joint keeps when tracking along a direction
DIRECTION_FLOOR = 0.2


class TimingError(RuntimeError):
    """Ruckig failed on its input, or the input was not finite. (A state beyond a velocity or
    acceleration limit is accepted: Ruckig brings it back within the limits.)"""


def _finite(s: State, what: str) -> None:
    if not ((np.isfinite(s.q)).all() and (np.isfinite(s.dq)).all() and (np.isfinite(s.ddq)).all()):
        raise TimingError(f"{what}: the state is not finite")


@dataclass(frozen=True)
class State:
    """A setpoint: position (6,) [rad], velocity (6,) [rad/s], acceleration (6,) [rad/s^2]."""

    q: FloatArray
    dq: FloatArray
    ddq: FloatArray

    @staticmethod
    def rest(q: FloatArray) -> State:
        return State(np.array(q, dtype=np.float64), np.zeros(6), np.zeros(6))

    def at_rest(self, tol_rad_s: float = 1e-6) -> bool:
        """Velocity (and acceleration, in rad/s^2) within ``tol_rad_s`` of zero on every joint."""
        return bool((np.abs(self.dq) <= tol_rad_s).all() and (np.abs(self.ddq) <= tol_rad_s).all())


class BrakingTrajectory:
    """The jerk-limited stop from a state: ``duration_s``, ``position(t)``, ``state(t)`` and ``end()``."""

    def __init__(self, traj: ruckig.Trajectory) -> None:
        self._traj = traj
        self.duration_s = float(traj.duration)

    def end(self) -> FloatArray:
        """Where the robot comes to rest (6,) [rad]."""
        return np.array(self._traj.at_time(self.duration_s)[0], dtype=np.float64)

    def position(self, t_s: float) -> FloatArray:
        """Position (6,) [rad] at time t [s] from the start of the stop."""
        return np.array(self._traj.at_time(t_s)[0], dtype=np.float64)

    def state(self, t_s: float) -> State:
        """Position, velocity and acceleration (6,) each at time t [s] from the start of the stop."""
        p, v, a = self._traj.at_time(t_s)
        return State(np.array(p, dtype=np.float64), np.array(v, dtype=np.float64), np.array(a, dtype=np.float64))


class TimeParameterizer:
    """Ruckig at the servo period ``dt_s``; ``state`` is the last committed setpoint.

    Each step computes the whole time-optimal trajectory from the committed state (Ruckig's
    offline ``calculate``, ~1-5 us) and samples it one period ahead. Nothing is cached between
    ticks, so a candidate that is not committed leaves no trace, and the stop computed for
    certification is exactly the stop ``brake`` follows.
    """

    def __init__(self, limits: JointLimits, dt_s: float) -> None:
        self.limits = limits
        self.dt_s = dt_s
        self._otg = ruckig.Ruckig(6)
        self._in_track = self._input(ruckig.ControlInterface.Position)
        self._in_brake = self._input(ruckig.ControlInterface.Velocity)
        self._scale: FloatArray | None = None  # the limit scaling last set on the tracking input
        #: the tracking input's acceleration, jerk and velocity limits as set (plain lists)
        self._scaled = (limits.acceleration_max.tolist(), limits.jerk_max.tolist(), limits.velocity_max.tolist())
        self._traj = ruckig.Trajectory(6)
        self.state = State.rest(np.zeros(6))

    def _input(self, interface: ruckig.ControlInterface) -> ruckig.InputParameter:
        inp = ruckig.InputParameter(6)
        inp.control_interface = interface
        inp.max_velocity = self.limits.velocity_max.tolist()
        inp.max_acceleration = self.limits.acceleration_max.tolist()
        inp.max_jerk = self.limits.jerk_max.tolist()
        inp.target_velocity = [0.0] * 6
        inp.target_acceleration = [0.0] * 6
        return inp

    def reset(self, q: FloatArray) -> None:
        """At rest at q (6,) [rad]."""
        self.state = State.rest(q)

    @staticmethod
    def _current(inp: ruckig.InputParameter, s: State) -> None:
        inp.current_position = s.q.tolist()
        inp.current_velocity = s.dq.tolist()
        inp.current_acceleration = s.ddq.tolist()

    def _solve(self, inp: ruckig.InputParameter, traj: ruckig.Trajectory, what: str, sync: bool) -> None:
        """With ``sync`` all joints arrive together (straight in joint space where they can);
        where Ruckig's synchronization fails numerically (it raises "error in step 2 ... for t
        sync" on some states), and without ``sync``, each joint on its own."""
        inp.synchronization = ruckig.Synchronization.Time if sync else ruckig.Synchronization.No
        try:
            res = self._otg.calculate(inp, traj)
        except ruckig.RuckigError:
            inp.synchronization = ruckig.Synchronization.No
            try:
                res = self._otg.calculate(inp, traj)
            except ruckig.RuckigError as err:
                raise TimingError(f"Ruckig {what} calculation failed: {str(err).strip().splitlines()[0]}") from None
        if res not in _OK:
            raise TimingError(f"Ruckig {what} calculation failed: {res}")

    def _next(self, inp: ruckig.InputParameter, what: str, sync: bool) -> State:
        self._solve(inp, self._traj, what, sync)
        p, v, a = self._traj.at_time(self.dt_s)
        return State(np.array(p), np.array(v), np.array(a))

    def _scale_limits(self, inp: ruckig.InputParameter, direction: FloatArray | None) -> None:
        """Each joint's velocity, acceleration and jerk limits in proportion to its share of
        the motion ``direction`` (6,), as large as the tightest joint allows (at least
        DIRECTION_FLOOR of its own): the joints' time-optimal profiles are then scaled copies of
        each other, so from rest, or moving along the direction, the robot moves on the straight
        joint-space line of the reference (unsynchronized joints would each arrive in their own
        time and bow the path, e.g. toward a bowl wall)."""
        lim = self.limits
        bases = (lim.acceleration_max, lim.jerk_max, lim.velocity_max)
        # the cache key: the direction's shares, or (no direction) a key no share vector equals
        if direction is None or not direction.any():
            scale = np.full(6, -1.0)
        else:
            scale = np.abs(direction) / np.max(np.abs(direction))
        if self._scale is not None and np.array_equal(scale, self._scale):
            return  # the same direction as last tick: the limits are set already
        self._scale = scale
        if scale[0] < 0.0:  # no direction: the full limits
            limits = [b.tolist() for b in bases]
        else:
            # each joint's limits in proportion to its share of the motion, as large as the tightest
            # joint allows (the wrist's limits are twice the shoulder's: scaled by the share alone,
            # the wrist ran ahead of the line and bowed the path)
            moving = scale > 0.0
            limits = []
            for b in bases:
                k = float(np.min(b[moving] / scale[moving]))
                limits.append(np.maximum(scale * k, DIRECTION_FLOOR * b).tolist())
        a, j, v = limits
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = v, a, j
        self._scaled = (a, j, v)

    def track(
        self,
        goal_q: FloatArray,
        goal_dq: FloatArray,
        final_q: FloatArray | None = None,
        direction: FloatArray | None = None,
    ) -> State:
        """The next setpoint (not committed) toward a reference at ``goal_q`` (6,) [rad] moving at
        ``goal_dq`` (6,) [rad/s].

        The reference's velocity is capped, per joint, at what the setpoint can surely reach by
        accelerating straight toward it over the error d: with the acceleration limit
        (v^2 <= v0^2 + a d, half of it) and with the jerk limit from zero acceleration
        (x = j t^3 / 6, so v - v0 <= (j / 2) (6 d / j)^(2/3), halved): asked to arrive at a far
        reference already at its speed, a time-optimal trajectory would first back away to run
        up (a policy that jumps makes the first-order hold's speed arbitrary). Given ``final_q``
        (6,), where the reference will come to rest, it is also capped at the speed from which
        the setpoint can stop there, so the robot does not overshoot a target it lags.
        """
        inp = self._in_track
        s = self.state
        # plain floats: six-element numpy operations cost 1-3 us each, this runs every servo tick
        q, dq, ddq = s.q.tolist(), s.dq.tolist(), s.ddq.tolist()
        g, gv = goal_q.tolist(), goal_dq.tolist()
        if not math.isfinite(sum(q) + sum(dq) + sum(ddq)):
            raise TimingError("track: the state is not finite")
        if not math.isfinite(sum(g) + sum(gv)):
            raise TimingError("track: the reference is not finite")
        fq = None if final_q is None else final_q.tolist()
        # the caps use the limits Ruckig gets (scaled by the direction): capped with the unscaled
        # ones, a joint with a small share was asked for a speed it could not reach in time, and
        # its time-optimal profile backed away first (from rest beside a bowl wall: into the wall,
        # where certification stopped every plan and the arm never left)
        self._scale_limits(inp, direction)
        amax, jmax, vmax = self._scaled
        v = []
        for i in range(6):
            e, gvi = g[i] - q[i], gv[i]
            if gvi * e >= 0.0:  # the reference runs away from the setpoint (or one of them is still)
                d = abs(e)
                reach = min(
                    math.sqrt(dq[i] * dq[i] + amax[i] * d), abs(dq[i]) + 0.25 * jmax[i] * (6.0 * d / jmax[i]) ** (2 / 3)
                )
                if fq is not None:  # the reference comes to rest at final_q: arrive slow enough to stop there
                    r = abs(fq[i] - g[i])
                    reach = min(reach, math.sqrt(amax[i] * r), 0.5 * jmax[i] * (r / jmax[i]) ** (2 / 3))
                gvi = math.copysign(min(abs(gvi), reach), gvi)
            v.append(max(-vmax[i], min(vmax[i], gvi)))
        inp.current_position, inp.current_velocity, inp.current_acceleration = q, dq, ddq
        inp.target_position = g
        inp.target_velocity = v
        # no synchronization: to arrive together at a MOVING reference, a joint with time to
        # spare would first back away (a time-synchronized profile to a non-zero target velocity)
        nxt = self._next(inp, "track", sync=False)
        if not any(gv) and (np.abs(nxt.q - goal_q) <= SNAP_RAD).all() and nxt.at_rest(SNAP_RAD):
            return State.rest(goal_q)  # arrived: exactly at rest (not at a denormal speed)
        return nxt

    def brake(self) -> State:
        """The next setpoint (not committed) of the jerk-limited stop from the current state."""
        _finite(self.state, "brake")
        if self.state.at_rest(0.0) and not (self.state.ddq).any():
            return State.rest(self.state.q)
        self._current(self._in_brake, self.state)
        return self._next(self._in_brake, "brake", sync=True)

    def commit(self, s: State) -> None:
        self.state = s

    def braking_trajectory(self, s: State) -> BrakingTrajectory:
        """The whole stop from state ``s`` (the same computation ``brake`` samples)."""
        _finite(s, "braking")
        self._current(self._in_brake, s)
        traj = ruckig.Trajectory(6)
        self._solve(self._in_brake, traj, "braking", sync=True)
        return BrakingTrajectory(traj)


def bare_calculate_seconds(limits: JointLimits, dt_s: float, n: int = 2000, seed: int = 0) -> FloatArray:
    """Wall time [s] of n bare Ruckig position-interface calculations plus one sample, from
    random states within the limits to random targets: the library's own cost, for benchmarks."""
    rng = np.random.default_rng(seed)
    otg, traj = ruckig.Ruckig(6), ruckig.Trajectory(6)
    inp = ruckig.InputParameter(6)
    inp.max_velocity = limits.velocity_max.tolist()
    inp.max_acceleration = limits.acceleration_max.tolist()
    inp.max_jerk = limits.jerk_max.tolist()
    out = np.empty(n)
    for i in range(n):
        inp.current_position = rng.uniform(-1, 1, 6).tolist()
        inp.current_velocity = (rng.uniform(-0.5, 0.5, 6) * limits.velocity_max).tolist()
        inp.current_acceleration = [0.0] * 6
        inp.target_position = rng.uniform(-1, 1, 6).tolist()
        t0 = time.perf_counter()
        otg.calculate(inp, traj)
        traj.at_time(dt_s)
        out[i] = time.perf_counter() - t0
    return out
