"""From a policy's joint target to servo setpoints: certify ahead, commit, then sample.

Once per new target (policy rate, ``plan``/``submit``, off the servo tick):
  1. validation: 6 finite numbers, within the position limits, no older than ``max_target_age_s``;
     otherwise dropped (the robot keeps its committed segment);
  2. level spoon: a loaded spoon's target near or in the carry zone is projected by the
     differential-IK QP so that the dish's tilt stays within the bound (``safety.level_ik``);
  3. planning: from the state the committed segment has at the switch time (known exactly: it is
     a table), Ruckig tracks a first-order hold of the targets, servo period by servo period, for
     ``horizon_s`` (``safety.timing``), then the jerk-limited stop from there;
  4. certification (``safety.certify``): the path of setpoints in boxes, and the stop from points
     at most ``checkpoint_s`` apart along it; where that fails, tick by tick (the boxes, the exact
     fallback, the leave-a-boundary rule) up to the first tick that fails, and the segment ends with
     the certified stop from the last tick that passed. Nothing certified: the target is rejected
     and the robot follows the committed segment, which ends in its own certified stop.
Every servo tick (``step``, cheap): the committed segment is sampled (``safety.segment``), checked
(finite, limits, continuity), and the silence watchdog runs: a silent policy ends in the segment's
stop and a hold; silent for ``stop_after_s``, the robot stops.

``MinimalPipeline`` (``safety: off``) keeps validation, a velocity- and acceleration-limited
tracking filter planned the same way, and the last-line check: the baseline.
"""

from __future__ import annotations

import abc
import enum
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from safety.certify import Certifier
from safety.collision import CollisionModel
from safety.kinematics import Kinematics
from safety.level_ik import LevelSpoonIK
from safety.limits import CartesianLimits, JointLimits
from safety.segment import Mode, Segment, SegmentFollower
from safety.timing import BrakingTrajectory, State, TimeParameterizer, TimingError
from safety.tracking import TrackingFilter
from safety.watchdog import Action, Watchdog

FloatArray = NDArray[np.float64]

#: the first-order hold asks at most this fraction of a joint's velocity limit
HOLD_SPEED_FRACTION = 0.5
STAGES = ("validate", "level_ik", "timing", "certify", "watchdog", "last_line")
__all__ = ["STAGES", "MinimalPipeline", "Mode", "Outcome", "Pipeline", "SafetyPipeline", "Verdict"]


class Outcome(enum.Enum):
    """What a stage did with a command."""

    ACCEPTED = "accepted"
    MODIFIED = "modified"  # changed (levelled, shortened to a certified stop) and passed on
    REJECTED = "rejected"  # dropped: the robot keeps its committed motion


@dataclass(frozen=True)
class Verdict:
    """What a stage decided: ``ok`` False means it changed or refused the command; ``reason``
    says why; ``magnitude`` how much (max |change| [rad], or the offending value)."""

    stage: str
    ok: bool
    reason: str = ""
    magnitude: float = 0.0
    outcome: Outcome | None = None

    def __post_init__(self) -> None:
        if self.outcome is None:
            object.__setattr__(self, "outcome", Outcome.ACCEPTED if self.ok else Outcome.REJECTED)


@dataclass(frozen=True)
class PipelineOutput:
    """A setpoint q, dq, ddq, each shape (6,) [rad, rad/s, rad/s^2], with ``stop`` True when the
    robot must stop (the last-line check refused it, or a watchdog stopped the run); ``mode``
    (``Mode``) and ``loaded`` of the setpoint; ``goal`` the target being tracked (6,) [rad]."""

    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    stop: bool
    verdicts: tuple[Verdict, ...]
    mode: int = Mode.HOLD
    loaded: bool = False
    goal: FloatArray | None = None


@dataclass
class StageTimes:
    """Wall time [s] each stage took on the last plan (0 when it did not run)."""

    validate: float = 0.0
    level_ik: float = 0.0
    timing: float = 0.0
    certify: float = 0.0
    path_checks: int = 0  # configurations certification checked: boxes over the setpoints between checkpoints
    stop_checks: int = 0  # the stops from the checkpoints
    fine_checks: int = 0  # tick by tick, where a checkpoint's part failed

    @property
    def samples(self) -> int:
        """Configurations certification checked on the last plan, all parts."""
        return self.path_checks + self.stop_checks + self.fine_checks

    def clear(self) -> None:
        self.validate = self.level_ik = self.timing = self.certify = 0.0
        self.path_checks = self.stop_checks = self.fine_checks = 0


@dataclass
class Plan:
    """The outcome of one new target: its verdicts, and the segment to commit (None: rejected)."""

    verdicts: list[Verdict] = field(default_factory=list)
    segment: Segment | None = None

    @property
    def verdict(self) -> Verdict:
        """The decisive verdict: the first that changed or refused the target, else acceptance."""
        return next((v for v in self.verdicts if not v.ok), self.verdicts[0])


class Pipeline(Protocol):
    """The contract between the executor and either layer."""

    limits: JointLimits
    watchdog: Watchdog
    times: StageTimes
    interventions: Counter[str]
    follower: SegmentFollower
    loaded: bool

    def reset(self, q: FloatArray, now: float) -> Verdict: ...

    def new_segment(self) -> None: ...

    def plan(self, q: object, t_obs: float, now: float, switch_t: float | None = None) -> Plan: ...

    def submit(self, q: object, t_obs: float, now: float) -> Verdict: ...

    def committed_to(self, seg: Segment, accepted: bool) -> None: ...

    def silence(self, now: float) -> tuple[bool, Verdict | None]: ...

    def step(self, now: float) -> PipelineOutput: ...


def validate_target(
    q: object, t_obs: float, now: float, limits: JointLimits, max_age_s: float
) -> tuple[Verdict, FloatArray | None]:
    """Stage 1: a target must be 6 finite numbers within the position limits and no older than
    ``max_age_s``. Returns the verdict and the target as an array (None when rejected)."""
    try:
        a = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        return Verdict("validate", False, "target is not numeric"), None
    if a.shape != (6,):
        return Verdict("validate", False, f"target has shape {a.shape}, expected (6,)"), None
    if not (np.isfinite(a)).all():
        return Verdict("validate", False, "target is not finite (NaN or inf)"), None
    age = now - t_obs
    if not np.isfinite(age) or age > max_age_s:
        return Verdict("validate", False, f"target is {age:.3f} s old (max {max_age_s} s)", float(age)), None
    lo, hi = limits.position_min, limits.position_max
    if (a < lo).any() or (a > hi).any():
        over = float(np.max(np.maximum(lo - a, a - hi)))
        j = int(np.argmax(np.maximum(lo - a, a - hi)))
        return Verdict("validate", False, f"joint {j} target outside position limits by {over:.3f} rad", over), None
    return Verdict("validate", True), a


def default_horizon_s(hold_period_s: float, wd: Watchdog) -> float:
    """Two policy periods (one late target still finds the robot tracking), within the silence hold."""
    return max(hold_period_s, min(2.0 * hold_period_s, wd.hold_after_s))


class _Base(abc.ABC):
    """What both layers share: validation, the first-order hold reference, the committed segment
    and its follower, the silence watchdog (the full layer only), and the servo-tick ``step``."""

    silence_watchdog = True

    def __init__(
        self, limits: JointLimits, dt: float, hold_period_s: float, max_age_s: float, horizon_s: float, wd: Watchdog
    ) -> None:
        if horizon_s < hold_period_s - 1e-12 or (self.silence_watchdog and horizon_s > wd.hold_after_s + 1e-12):
            raise ValueError(
                f"the planning horizon {horizon_s} s must cover one policy period ({hold_period_s} s)"
                + (f" and end before the silence hold ({wd.hold_after_s} s)" if self.silence_watchdog else "")
            )
        self.limits, self.dt, self.watchdog = limits, dt, wd
        self.hold_period_s, self.max_age_s = hold_period_s, max_age_s
        self.horizon_ticks = round(horizon_s / dt)
        self.times = StageTimes()
        self.interventions: Counter[str] = Counter()
        self.follower = SegmentFollower(limits, dt)
        self.committed = Segment.rest(np.zeros(6), 0.0, dt)
        self.loaded = False
        self.mode = Mode.HOLD
        self._ids = 0
        self._from = np.zeros(6)
        self._to = np.zeros(6)
        self._t_start = 0.0
        self._duration_s = hold_period_s
        self._silence_reported = False
        self._loaded_t = -math.inf
        self._pending_loaded = (False, -math.inf)

    def _start(self, q: FloatArray, now: float) -> None:
        self._from = np.array(q, dtype=np.float64)
        self._to = self._from.copy()
        self._t_start = now
        self.committed = Segment.rest(q, now, self.dt)
        self.follower.reset(self.committed)
        self.watchdog.reset(now)
        self.mode = Mode.HOLD

    def goal(self, now: float) -> tuple[FloatArray, FloatArray]:
        """The first-order hold goal at ``now``: position (6,) [rad] and its velocity (6,) [rad/s]."""
        s = (now - self._t_start) / self._duration_s
        if s >= 1.0:
            return self._to, np.zeros(6)
        s = max(s, 0.0)
        return self._from + s * (self._to - self._from), (self._to - self._from) / self._duration_s

    def _accept(self, a: FloatArray, t_s: float, start: FloatArray | None) -> None:
        """The goal ramps to ``a`` from ``t_s`` over one policy period, or longer where that would
        ask any joint for more than HOLD_SPEED_FRACTION of its velocity limit (a jumping policy)."""
        self._from = self.goal(t_s)[0].copy() if start is None else np.array(start, dtype=np.float64)
        self._to = a
        self._t_start = t_s
        need = float(np.max(np.abs(a - self._from) / (HOLD_SPEED_FRACTION * self.limits.velocity_max)))
        self._duration_s = max(self.hold_period_s, need)

    def _start_state(self, t_s: float) -> tuple[State, int, bool]:
        """The committed state one tick before the switch time, its mode, and whether the spoon is
        loaded by then (loaded already, or a committed row not yet accounted for dips)."""
        c = self.committed
        i = c.index(t_s - self.dt)
        j = c.index(self._loaded_t) + 1 if self._loaded_t >= c.t0 else 0
        loaded = self.loaded or bool(c.dips[j : i + 1].any())
        self._pending_loaded = (loaded, t_s - self.dt)
        return State(c.q[i].copy(), c.dq[i].copy(), c.ddq[i].copy()), int(c.mode[i]), loaded

    @abc.abstractmethod
    def plan(self, q: object, t_obs: float, now: float, switch_t: float | None = None) -> Plan:
        """Validate a target and build the segment toward it that takes over at ``switch_t``."""

    def _new_id(self) -> int:
        self._ids += 1
        return self._ids

    def new_segment(self) -> None:
        """A new scoop begins (the spoon was emptied): the committed rows no longer load it."""
        self.loaded = False
        self._loaded_t = max(self._loaded_t, self.committed.t_end)

    def submit(self, q: object, t_obs: float, now: float) -> Verdict:
        """Plan for a new target switching in at ``now`` and commit it (one process: simulated time)."""
        p = self.plan(q, t_obs, now)
        if p.segment is not None:
            self.committed_to(p.segment, self.follower.offer(p.segment, now))
        return p.verdict

    def committed_to(self, seg: Segment, accepted: bool) -> None:
        """Whether the servo took ``seg`` (a segment that arrived after its switch time is refused)."""
        if accepted:
            self.committed = seg
            loaded, t = self._pending_loaded
            if t >= self._loaded_t:
                self.loaded, self._loaded_t = self.loaded or loaded, t
        else:
            self.interventions["timing"] += 1

    def silence(self, now: float) -> tuple[bool, Verdict | None]:
        """The silence watchdog at ``now``: (stop, verdict). Holding needs nothing done (the committed
        segment ends in its certified stop within the horizon); it is reported once per silence."""
        if not self.silence_watchdog:
            return False, None
        action, why = self.watchdog.silence(now)
        if action is Action.STOP:
            self.interventions["watchdog"] += 1
            return True, Verdict("watchdog", False, why)
        if action is Action.HOLD and not self._silence_reported:
            self._silence_reported = True
            self.interventions["watchdog"] += 1
            return False, Verdict("watchdog", False, f"braking to a stop: {why}", outcome=Outcome.MODIFIED)
        return False, None

    def step(self, now: float) -> PipelineOutput:
        """One servo tick: sample the committed segment, check it, run the silence watchdog."""
        stop, wv = self.silence(now)
        smp = self.follower.sample(now)
        if smp.dips and not self.loaded:
            self.loaded = True
        self._loaded_t = now
        self.mode = Mode(smp.mode)
        verdicts: tuple[Verdict, ...] = () if wv is None else (wv,)
        if smp.check:
            self.interventions["last_line"] += 1
            verdicts = (*verdicts, Verdict("last_line", False, smp.check))
            stop = True
        q, dq, ddq = smp.q.copy(), smp.dq.copy(), smp.ddq.copy()
        return PipelineOutput(q, dq, ddq, stop, verdicts, smp.mode, self.loaded, self._to)

    def _validate(self, q: object, t_obs: float, now: float, plan: Plan) -> FloatArray | None:
        t0 = time.perf_counter()
        v, a = validate_target(q, t_obs, now, self.limits, self.max_age_s)
        self.times.validate = time.perf_counter() - t0
        plan.verdicts.append(v)
        if a is None:
            self.interventions["validate"] += 1
        return a

    def _received(self, now: float) -> None:
        self.watchdog.target_received(now)
        self._silence_reported = False


def _segment(
    seg_id: int, t0: float, dt: float, rows: list[State], modes: list[int], dips: list[bool], t_obs: float, base: int
) -> Segment:
    return Segment(
        seg_id,
        t0,
        dt,
        np.array([r.q for r in rows]),
        np.array([r.dq for r in rows]),
        np.array([r.ddq for r in rows]),
        np.array(modes, dtype=np.int8),
        np.array(dips, dtype=bool),
        t_obs,
        base,
    )


class MinimalPipeline(_Base):
    """Validate -> first-order hold + tracking filter (planned ahead) -> last-line check."""

    #: after the horizon the filter goes on toward the final target until at rest, at most this long [s]
    SETTLE_S = 2.0
    silence_watchdog = False  # the baseline tracks its last target however long the policy is silent

    def __init__(
        self,
        limits: JointLimits,
        servo_dt_s: float,
        hold_period_s: float,
        max_target_age_s: float,
        watchdog: Watchdog | None = None,
        horizon_s: float | None = None,
    ) -> None:
        wd = watchdog or Watchdog(0.3, 1.0, 50)
        horizon = horizon_s or default_horizon_s(hold_period_s, wd)
        super().__init__(limits, servo_dt_s, hold_period_s, max_target_age_s, horizon, wd)
        self.filter = TrackingFilter(limits, np.zeros(6), servo_dt_s)

    def reset(self, q: FloatArray, now: float) -> Verdict:
        """Start at rest at q (6,) [rad], holding it."""
        self._start(q, now)
        return Verdict("reset", True)

    def plan(self, q: object, t_obs: float, now: float, switch_t: float | None = None) -> Plan:
        plan = Plan()
        a = self._validate(q, t_obs, now, plan)
        if a is None:
            return plan
        self._received(now)
        t_s = now if switch_t is None else switch_t
        start, mode, _ = self._start_state(t_s)
        self._accept(a, t_s, None if mode == Mode.TRACK else start.q)
        t0 = time.perf_counter()
        f = self.filter
        f.q, f.dq, f.ddq = start.q.copy(), start.dq.copy(), start.ddq.copy()
        rows: list[State] = []
        n_max = self.horizon_ticks + int(self.SETTLE_S / self.dt)
        for i in range(n_max):
            g, gv = self.goal(t_s + i * self.dt)
            f.step(g, gv, self._to)
            rows.append(State(f.q.copy(), f.dq.copy(), f.ddq.copy()))
            if i >= self.horizon_ticks and not (f.dq).any() and np.array_equal(f.q, self._to):
                break
        rows.append(State.rest(rows[-1].q))
        modes = [int(Mode.TRACK)] * (len(rows) - 1) + [int(Mode.HOLD)]
        plan.segment = _segment(
            self._new_id(), t_s, self.dt, rows, modes, [False] * len(rows), t_obs, self.committed.id
        )
        self.times.timing = time.perf_counter() - t0
        return plan


class SafetyPipeline(_Base):
    """The full layer (see the module docstring)."""

    def __init__(
        self,
        limits: JointLimits,
        cartesian: CartesianLimits,
        kinematics: Kinematics,
        collision: CollisionModel,
        level_ik: LevelSpoonIK,
        watchdog: Watchdog,
        *,
        servo_dt_s: float,
        hold_period_s: float,
        max_target_age_s: float,
        projection_lead_m: float,
        sample_spacing_m: float,
        max_samples: int,
        horizon_s: float | None = None,
        checkpoint_s: float = 0.02,
        stop_model: Callable[[State], BrakingTrajectory] | None = None,
    ) -> None:
        """``stop_model``: the stop from a state that certification checks; default (and the only
        safe choice) the jerk-limited stop the segment commits. Mutation tests replace it."""
        horizon = horizon_s or default_horizon_s(hold_period_s, watchdog)
        super().__init__(limits, servo_dt_s, hold_period_s, max_target_age_s, horizon, watchdog)
        self.cart, self.kin, self.collision, self.level_ik = cartesian, kinematics, collision, level_ik
        self.timing = TimeParameterizer(limits, servo_dt_s)
        self.certifier = Certifier(
            limits,
            cartesian,
            kinematics,
            collision,
            stop_model or self.timing.braking_trajectory,
            sample_spacing_m=sample_spacing_m,
            max_samples=max_samples,
        )
        self.projection_lead_m = projection_lead_m
        self.checkpoint_ticks = max(1, math.floor(checkpoint_s / servo_dt_s + 1e-9))
        #: ticks certified one by one (near a boundary) per plan at most; the segment ends there
        self.fine_ticks = 3 * self.checkpoint_ticks
        self.brake_reason = ""
        # between two setpoints a joint leaves the segment joining them by at most a dt^2 / 8
        self._path_slack = limits.acceleration_max * servo_dt_s**2 / 8.0 + 1e-12

    def in_carry_zone(self, tip: FloatArray, loaded: bool) -> bool:
        return self.certifier.in_carry_zone(tip, loaded)

    def reset(self, q: FloatArray, now: float) -> Verdict:
        """Start at rest at q (6,) [rad]. The verdict is not ok when q itself is not safe (the
        caller must not start: the layer cannot certify any motion from there)."""
        q = np.asarray(q, dtype=np.float64)
        self._start(q, now)
        self.timing.reset(q)
        self.certifier.forget()
        self.loaded = self.certifier.dips(self.certifier.tip(q))
        c = self.certifier.state(State.rest(q), self.loaded)
        if not c.ok:
            return Verdict("certify", False, f"the start configuration is not safe: {c.reason}")
        return Verdict("reset", True)

    # --- a new target ----------------------------------------------------------------------------
    def plan(self, q: object, t_obs: float, now: float, switch_t: float | None = None) -> Plan:
        """Validate, level, plan and certify a segment toward target q that takes over at
        ``switch_t`` (default ``now``) [s]; ``Plan.segment`` None: rejected."""
        plan = Plan()
        a = self._validate(q, t_obs, now, plan)
        if a is None:
            return plan
        t_s = now if switch_t is None else switch_t
        start, mode, loaded = self._start_state(t_s)
        cert = self.certifier
        t1 = time.perf_counter()
        tip = cert.tip(a)
        if (loaded or cert.dips(tip)) and tip[2] > (
            self.cart.rim_z_m + self.cart.carry_zone_height_m - self.projection_lead_m
        ):
            proj = self.level_ik.project(a)
            self.times.level_ik = time.perf_counter() - t1
            if not proj.ok:
                self.interventions["level_ik"] += 1
                plan.verdicts.append(
                    Verdict("level_ik", False, f"cannot level the spoon at this target: {proj.reason}")
                )
                return plan
            if proj.changed:
                self.interventions["level_ik"] += 1
                before, after = np.rad2deg(proj.tilt_before_rad), np.rad2deg(proj.tilt_after_rad)
                change = float(np.max(np.abs(proj.q - a)))
                why = f"tilt {before:.1f} deg projected to {after:.1f}"
                plan.verdicts.append(Verdict("level_ik", False, why, change, Outcome.MODIFIED))
                a = np.asarray(proj.q, dtype=np.float64)
        self._received(now)
        self._accept(a, t_s, None if mode == Mode.TRACK else start.q)
        t2 = time.perf_counter()
        rows, dips, why = self._track_rows(start, t_s)
        t3 = time.perf_counter()
        n_ok, reason = self._certify_rows(start, rows, dips, loaded)
        t4 = time.perf_counter()
        self.times.timing, self.times.certify = t3 - t2, t4 - t3
        if n_ok < len(rows) or why:
            reason = reason or why
            self.interventions["certify" if n_ok < len(rows) and not why else "timing"] += 1
            self.brake_reason = reason
        if n_ok == 0:
            plan.verdicts.append(Verdict("certify", False, f"cannot certify any motion toward the target: {reason}"))
            return plan
        if n_ok < len(rows):
            change = float(np.max(np.abs(rows[-1].q - rows[n_ok - 1].q)))
            why = f"braking to a stop: {reason}"
            plan.verdicts.append(Verdict("certify", False, why, change, Outcome.MODIFIED))
        seg = self._with_stop(rows[:n_ok], dips[:n_ok], t_s, t_obs)
        if seg is None:
            plan.verdicts.append(Verdict("timing", False, f"cannot brake: {self.brake_reason}"))
            return plan
        plan.segment = seg
        return plan

    def _track_rows(self, start: State, t_s: float) -> tuple[list[State], list[bool], str]:
        """Ruckig tracking of the first-order hold from ``start``, one row per servo tick from
        ``t_s``, for the horizon (fewer where Ruckig fails: the reason is returned)."""
        tp, cert = self.timing, self.certifier
        tp.commit(start)
        rows: list[State] = []
        dips: list[bool] = []
        direction = self._to - self._from
        for i in range(self.horizon_ticks):
            g, gv = self.goal(t_s + i * self.dt)
            try:
                s = tp.track(g, gv, self._to, direction)
            except TimingError as err:
                return rows, dips, str(err)
            tp.commit(s)
            rows.append(s)
            dips.append(cert.dips(cert.tip(s.q)))
        return rows, dips, ""

    def _certify_rows(self, start: State, rows: list[State], dips: list[bool], loaded: bool) -> tuple[int, str]:
        """How many leading rows are certified, each with the stop from it where the segment may end
        (the fast way: boxes over the path and the stops from checkpoints; where a checkpoint's part
        fails, tick by tick, at most ``fine_ticks`` ticks per plan), and why the next one failed."""
        cert, tm = self.certifier, self.times
        tm.path_checks = tm.stop_checks = tm.fine_checks = 0
        n = len(rows)
        if n == 0:
            return 0, ""
        q = np.array([start.q] + [r.q for r in rows])
        loaded_rows = np.logical_or.accumulate(np.array(dips)) | loaded
        done = -1  # rows up to and including this one are certified, with the stop from it
        fine_left = self.fine_ticks
        for c in [*range(self.checkpoint_ticks - 1, n - 1, self.checkpoint_ticks), n - 1]:
            ld = bool(loaded_rows[c])
            path = cert.path(q[done + 1 : c + 2], ld, self._path_slack)
            tm.path_checks += path.checks
            if path.ok:
                stop = cert.state(rows[c], ld)
                tm.stop_checks += stop.checks
                if stop.ok:
                    done = c
                    continue
            prev = start if done < 0 else rows[done]
            for i in range(done + 1, c + 1):
                if fine_left == 0:
                    return done + 1, "the motion near a boundary needs more than one plan to certify"
                fine_left -= 1
                c1 = cert.step(rows[i], prev, bool(loaded_rows[i]))
                tm.fine_checks += c1.checks
                if not c1.ok:
                    return done + 1, c1.reason
                done, prev = i, rows[i]
        return n, ""

    def _with_stop(self, rows: list[State], dips: list[bool], t_s: float, t_obs: float) -> Segment | None:
        """The segment: ``rows``, then the certified stop from the last one sampled every tick, then rest."""
        last = rows[-1]
        try:
            traj = self.timing.braking_trajectory(last)
        except TimingError as err:
            self.brake_reason = str(err)
            return None
        cert = self.certifier
        modes = [int(Mode.TRACK)] * len(rows)
        rows, dips = list(rows), list(dips)
        n_brake = math.ceil(traj.duration_s / self.dt - 1e-9)
        for k in range(1, n_brake):
            s = traj.state(k * self.dt)
            rows.append(s)
            modes.append(int(Mode.BRAKE))
            dips.append(cert.dips(cert.tip(s.q)))
        end = traj.end() if n_brake else last.q
        rows.append(State.rest(end))
        modes.append(int(Mode.HOLD))
        dips.append(cert.dips(cert.tip(end)) if n_brake else dips[-1])
        return _segment(self._new_id(), t_s, self.dt, rows, modes, dips, t_obs, self.committed.id)
