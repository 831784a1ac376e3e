"""Committed segments and the servo-side follower.

A ``Segment`` is a table of servo setpoints, one per servo period from ``t0``: the planned motion
toward a target, then the certified jerk-limited stop at its end, and (implicitly) rest at the
last row from then on. The planner (``safety.pipeline``) builds and certifies a segment once per
new target; the servo loop only samples the committed one (``SegmentFollower``), with cheap
checks: finite, within the joint limits, continuous with the last command.

Everything here is plain numpy on small arrays, so the same follower runs in the servo process.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safety.limits import JointLimits

FloatArray = NDArray[np.float64]

#: relative tolerance of the last-line velocity/acceleration check, absolute position tolerance [rad]
LIMIT_REL_TOL = 1e-6
POSITION_TOL_RAD = 1e-9


class Mode(enum.IntEnum):
    """What a setpoint row does (telemetry code 0, 1, 2)."""

    TRACK = 0
    BRAKE = 1
    HOLD = 2


@dataclass(frozen=True)
class Segment:
    """Setpoints from ``t0`` [s], one every ``dt`` [s]: ``q``, ``dq``, ``ddq`` (n, 6) [rad, rad/s,
    rad/s^2], ``mode`` (n,) int8 (``Mode``), ``dips`` (n,) bool (the spoon tip is below the rim over the
    bowl at that row). The last row is at rest; past it the robot holds it. ``id`` counts the planner's
    segments; ``t_obs`` is the time of the observation the target came from [s] (for latency)."""

    id: int
    t0: float
    dt: float
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    mode: NDArray[np.int8]
    dips: NDArray[np.bool_]
    t_obs: float = math.nan
    base_id: int = -1  # the segment it was planned from (-1: none); the follower refuses it on any other

    def __post_init__(self) -> None:
        for a in (self.q, self.dq, self.ddq, self.mode, self.dips):
            a.setflags(write=False)  # a committed segment is immutable: it was checked once, as a whole

    @property
    def rows(self) -> int:
        return int(self.q.shape[0])

    @property
    def t_end(self) -> float:
        """Time [s] of the last row (at rest from then on)."""
        return self.t0 + (self.rows - 1) * self.dt

    def index(self, t: float) -> int:
        """The row of the servo tick at ``t`` [s] (clamped to the table)."""
        i = round((t - self.t0) / self.dt)
        return min(max(i, 0), self.rows - 1)

    @staticmethod
    def rest(q: FloatArray, t0: float, dt: float, seg_id: int = 0) -> Segment:
        """Holding q (6,) [rad] from t0."""
        z = np.zeros((1, 6))
        return Segment(
            seg_id,
            t0,
            dt,
            np.array(q, dtype=np.float64).reshape(1, 6),
            z.copy(),
            z.copy(),
            np.array([Mode.HOLD], dtype=np.int8),
            np.zeros(1, dtype=bool),
        )

    def to_array(self) -> FloatArray:
        """The rows packed as (n, 20): q, dq, ddq, mode, dips (for shared memory)."""
        return np.concatenate(
            [self.q, self.dq, self.ddq, self.mode[:, None].astype(np.float64), self.dips[:, None].astype(np.float64)],
            axis=1,
        )

    @staticmethod
    def from_array(
        seg_id: int, t0: float, dt: float, rows: FloatArray, t_obs: float = math.nan, base_id: int = -1
    ) -> Segment:
        """From packed rows (n, ROW_WIDTH), which the segment then owns (its arrays are views)."""
        return Segment(  # views: ``rows`` is the caller's own copy
            seg_id,
            t0,
            dt,
            rows[:, 0:6],
            rows[:, 6:12],
            rows[:, 12:18],
            rows[:, 18].astype(np.int8),
            rows[:, 19] > 0.5,
            t_obs,
            base_id,
        )


#: columns of a packed segment row (Segment.to_array)
ROW_WIDTH = 20


@dataclass
class Sample:
    """One servo setpoint from the committed segment: q, dq, ddq (6,), its ``mode``, whether the tip
    dips there, the segment's id, and ``check``: '' or why the last-line check refused it."""

    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    mode: int
    dips: bool
    segment_id: int
    switched: bool
    check: str


class SegmentFollower:
    """Samples the committed segment at each servo tick's scheduled time and checks the setpoint.

    ``offer`` hands it a new segment (it becomes current at its ``t0``; one whose ``t0`` has already
    passed, or that was planned from another segment than the one it would follow, is refused: the
    robot keeps the old one and brakes at its end). Every sample gets the last-line check: finite;
    within the position, velocity and acceleration limits; continuous with the last sample (no joint
    moves more than its velocity limit allows over the periods between them). It is plain Python on
    18 floats (a few microseconds, the same every tick: numpy's per-call cost is higher on six
    numbers). A sample that fails carries the reason: the caller stops the robot, never guesses.
    """

    def __init__(self, limits: JointLimits, dt: float) -> None:
        self.limits = limits
        self.dt = dt
        self.current = Segment.rest(np.zeros(6), 0.0, dt)
        self.pending: Segment | None = None
        self.refused = 0
        vmax = limits.velocity_max * (1 + LIMIT_REL_TOL)
        amax = limits.acceleration_max * (1 + LIMIT_REL_TOL)
        self._qlo = (limits.position_min - POSITION_TOL_RAD).tolist()
        self._qhi = (limits.position_max + POSITION_TOL_RAD).tolist()
        self._vmax, self._amax = vmax.tolist(), amax.tolist()
        self._last: list[float] | None = None
        self._last_t = 0.0

    def reset(self, seg: Segment) -> None:
        self.current, self.pending = seg, None
        self._last = None

    @property
    def latest_id(self) -> int:
        """The segment a new one must be planned from: the pending one, else the current one."""
        return self.pending.id if self.pending is not None else self.current.id

    def offer(self, seg: Segment, now: float) -> bool:
        """Take ``seg`` to start at its ``t0``; False (refused) when its first tick is already past, it
        was planned from another segment than ``latest_id``, or it would replace a pending segment
        (not started yet) from a different switch time."""
        base = self.pending if self.pending is not None else self.current
        if seg.t0 < now - 0.5 * self.dt or (seg.base_id >= 0 and seg.base_id != base.id):
            self.refused += 1  # too late, or planned from a segment that is not the one it would follow
            return False
        p = self.pending
        if p is not None and seg.base_id >= 0 and abs(seg.t0 - p.t0) > 0.5 * self.dt:
            # planned from the pending segment's state at its own switch time, which the robot reaches
            # only by following that one first: taking it now would skip the pending one's rows
            self.refused += 1
            return False
        self.pending = seg
        return True

    def check(self, q: list[float], dq: list[float], ddq: list[float], t: float) -> str:
        """'' when the setpoint (each (6,), as lists) at ``t`` [s] passes the last-line check; else why."""
        qlo, qhi, vmax, amax = self._qlo, self._qhi, self._vmax, self._amax
        if not math.isfinite(sum(q) + sum(dq) + sum(ddq)):
            return "setpoint is not finite"
        last = self._last
        step = self.dt * max(1.0, round((t - self._last_t) / self.dt)) if last is not None else 0.0
        for j in range(6):
            if not qlo[j] <= q[j] <= qhi[j]:
                return "setpoint outside position limits"
            if abs(dq[j]) > vmax[j]:
                return "setpoint velocity over its limit"
            if abs(ddq[j]) > amax[j]:
                return "setpoint acceleration over its limit"
            if last is not None and abs(q[j] - last[j]) > vmax[j] * step + 1e-9:
                return "setpoint jumps from the last command (faster than the velocity limit)"
        return ""

    def sample(self, t: float) -> Sample:
        """The setpoint for the servo tick scheduled at ``t`` [s] (views into the segment's rows)."""
        switched = False
        p = self.pending
        if p is not None and t >= p.t0 - 0.5 * self.dt:
            self.current, self.pending, switched = p, None, True
        seg = self.current
        i = seg.index(t)
        q, dq, ddq = seg.q[i], seg.dq[i], seg.ddq[i]
        ql = q.tolist()
        why = self.check(ql, dq.tolist(), ddq.tolist(), t)
        if not why:
            self._last, self._last_t = ql, t
        return Sample(q, dq, ddq, int(seg.mode[i]), bool(seg.dips[i]), seg.id, switched, why)
