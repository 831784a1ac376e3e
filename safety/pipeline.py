"""The ordered chain from a policy's joint target to a servo setpoint; each stage gives a verdict.

On a new target (policy rate):
  1. validation: 6 finite numbers, within the position limits, no older than ``max_target_age_s``;
     otherwise dropped (the robot keeps its last safe target);
  2. level spoon: a loaded spoon's target near or in the carry zone is projected by the
     differential-IK QP so that the dish's tilt stays within the bound (``safety.level_ik``).
Every servo tick:
  3. time parameterization: one Ruckig update toward a first-order hold of the targets
     (``safety.timing``), under velocity, acceleration and jerk limits;
  4. certification: the candidate setpoint AND the whole jerk-limited stop from it are checked
     against the joint limits, the workspace, the carry-zone tilt bound and the clearance margins
     to the bowl mesh and the table (``safety.collision``). A candidate that fails is not sent:
     the robot follows the stop certified one tick earlier and holds; a new valid target resumes;
  5. last line: the setpoint itself is finite and within every joint limit, or the robot stops.
The watchdogs (``safety.watchdog``) run alongside: a silent policy makes it decelerate and hold,
then stop.

``MinimalPipeline`` (``safety: off``) keeps only stages 1, a velocity- and acceleration-limited
tracking filter, and 5: the baseline the full layer is compared against.
"""

from __future__ import annotations

import enum
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safety.collision import CollisionModel
from safety.kinematics import Kinematics
from safety.level_ik import LevelSpoonIK
from safety.limits import CartesianLimits, JointLimits
from safety.timing import State, TimeParameterizer, TimingError
from safety.tracking import TrackingFilter
from safety.watchdog import Action, Watchdog

FloatArray = NDArray[np.float64]

#: numerical tolerance of the last-line check: relative on velocity and acceleration, absolute on position
LIMIT_REL_TOL = 1e-6
POSITION_TOL_RAD = 1e-9
#: the tilt bound's numerical tolerance [rad]
TILT_TOL_RAD = 1e-6
#: the first-order hold asks at most this fraction of a joint's velocity limit
HOLD_SPEED_FRACTION = 0.5
#: certified joint-space boxes kept for reuse, and the slack [rad] added to each box checked
BOX_CACHE = 48
BOX_SLACK_RAD = 1e-3
#: the largest first step [rad] accepted by the resume-away-from-a-boundary rule
RESUME_STEP_RAD = 1e-3
STAGES = ("validate", "level_ik", "timing", "certify", "watchdog", "last_line")


@dataclass(frozen=True)
class Verdict:
    """What a stage decided: ``ok`` False means it changed or refused the command; ``reason``
    says why; ``magnitude`` how much (max |change| [rad], or the offending value)."""

    stage: str
    ok: bool
    reason: str = ""
    magnitude: float = 0.0


@dataclass(frozen=True)
class PipelineOutput:
    """A setpoint q, dq, ddq, each shape (6,) [rad, rad/s, rad/s^2], with ``stop`` True when the
    robot must stop (the last-line check refused it, or a watchdog stopped the run)."""

    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    stop: bool
    verdicts: tuple[Verdict, ...]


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


def last_line(q: FloatArray, dq: FloatArray, ddq: FloatArray, limits: JointLimits) -> Verdict:
    """Stage 5: the setpoint itself is finite and within every joint limit."""
    if not ((np.isfinite(q)).all() and (np.isfinite(dq)).all() and (np.isfinite(ddq)).all()):
        return Verdict("last_line", False, "setpoint is not finite")
    if not limits.within_position(q, tol=POSITION_TOL_RAD):
        return Verdict("last_line", False, "setpoint outside position limits")
    if (np.abs(dq) > limits.velocity_max * (1 + LIMIT_REL_TOL)).any():
        return Verdict("last_line", False, "setpoint velocity over its limit")
    if (np.abs(ddq) > limits.acceleration_max * (1 + LIMIT_REL_TOL)).any():
        return Verdict("last_line", False, "setpoint acceleration over its limit")
    return Verdict("last_line", True)


@dataclass
class StageTimes:
    """Wall time [s] each stage took on the last call (0 when it did not run)."""

    validate: float = 0.0
    level_ik: float = 0.0
    timing: float = 0.0
    certify: float = 0.0
    samples: int = 0

    def clear(self) -> None:
        self.validate = self.level_ik = self.timing = self.certify = 0.0
        self.samples = 0


class _HoldReference:
    """Validation and the first-order hold: an accepted target becomes the goal over one policy
    period, moving linearly from where the goal was; rejected targets are dropped."""

    loaded = False

    def __init__(self, limits: JointLimits, hold_period_s: float, max_target_age_s: float, watchdog: Watchdog) -> None:
        self.limits = limits
        self.watchdog = watchdog
        self.times = StageTimes()
        self.hold_period_s = hold_period_s
        self.max_age_s = max_target_age_s
        self._from = np.zeros(6)
        self._to = np.zeros(6)
        self._t_start = 0.0
        self._duration_s = hold_period_s
        self.interventions: Counter[str] = Counter()

    @property
    def mode_code(self) -> int:
        """For telemetry: 0 tracking, 1 braking, 2 holding."""
        return 0

    def _reset_hold(self, q: FloatArray, now: float) -> None:
        self._from = np.array(q, dtype=np.float64)
        self._to = self._from.copy()
        self._t_start = now

    def goal(self, now: float) -> tuple[FloatArray, FloatArray]:
        """The first-order hold goal at ``now``: position (6,) [rad] and its velocity (6,) [rad/s]."""
        s = (now - self._t_start) / self._duration_s
        if s >= 1.0:
            return self._to, np.zeros(6)
        s = max(s, 0.0)
        return self._from + s * (self._to - self._from), (self._to - self._from) / self._duration_s

    def _accept(self, a: FloatArray, now: float, start: FloatArray | None = None) -> None:
        """The goal ramps to ``a`` over one policy period, or longer where that would ask any
        joint for more than HOLD_SPEED_FRACTION of its velocity limit (a jumping policy)."""
        self._from = self.goal(now)[0] if start is None else np.array(start, dtype=np.float64)
        self._to = a
        self._t_start = now
        need = float(np.max(np.abs(a - self._from) / (HOLD_SPEED_FRACTION * self.limits.velocity_max)))
        self._duration_s = max(self.hold_period_s, need)

    def new_segment(self) -> None:
        """A new scoop begins (the spoon was emptied)."""


class MinimalPipeline(_HoldReference):
    """Validate -> first-order hold + tracking filter -> last-line check, one ``step`` per servo tick."""

    def __init__(
        self,
        limits: JointLimits,
        servo_dt_s: float,
        hold_period_s: float,
        max_target_age_s: float,
        watchdog: Watchdog | None = None,
    ) -> None:
        super().__init__(limits, hold_period_s, max_target_age_s, watchdog or Watchdog(0.3, 1.0, 50))
        self.dt = servo_dt_s
        self.filter = TrackingFilter(limits, np.zeros(6), servo_dt_s)

    def reset(self, q: FloatArray, now: float) -> Verdict:
        """Start at rest at q (6,) [rad], holding it."""
        self.filter.reset(q)
        self._reset_hold(q, now)
        return Verdict("reset", True)

    def submit(self, q: object, t_obs: float, now: float) -> Verdict:
        """Offer a new target; on acceptance the goal moves to it over one hold period."""
        t0 = time.perf_counter()
        verdict, a = validate_target(q, t_obs, now, self.limits, self.max_age_s)
        self.times.validate = time.perf_counter() - t0
        if a is not None:
            self._accept(a, now)
        else:
            self.interventions[verdict.stage] += 1
        return verdict

    def step(self, now: float) -> PipelineOutput:
        t0 = time.perf_counter()
        g, gv = self.goal(now)
        self.filter.step(g, gv, self._to)
        self.times.timing = time.perf_counter() - t0
        q, dq, ddq = self.filter.q.copy(), self.filter.dq.copy(), self.filter.ddq.copy()
        v = last_line(q, dq, ddq, self.limits)
        return PipelineOutput(q, dq, ddq, not v.ok, () if v.ok else (v,))


class Mode(enum.Enum):
    TRACK = "track"
    BRAKE = "brake"
    HOLD = "hold"


class SafetyPipeline(_HoldReference):
    """The full layer (stages 1-5 and the silence watchdog); see the module docstring."""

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
    ) -> None:
        super().__init__(limits, hold_period_s, max_target_age_s, watchdog)
        self.cart = cartesian
        self.kin = kinematics
        self.collision = collision
        self.level_ik = level_ik
        self.timing = TimeParameterizer(limits, servo_dt_s)
        self.dt = servo_dt_s
        self.projection_lead_m = projection_lead_m
        self.sample_spacing_m = sample_spacing_m
        self.max_samples = max_samples
        self.mode = Mode.HOLD
        self.loaded = False
        self.brake_reason = ""
        self._box_lo = np.zeros((BOX_CACHE, 6))
        self._box_hi = np.zeros((BOX_CACHE, 6))
        self._n_boxes = 0
        self._next_box = 0
        self._big_boxes_pass = True

    @property
    def mode_code(self) -> int:
        return (Mode.TRACK, Mode.BRAKE, Mode.HOLD).index(self.mode)

    # --- the carry rule --------------------------------------------------------------------------
    def _tip(self, q: FloatArray) -> FloatArray:
        """Spoon tip position (3,) [m] at q (runs forward kinematics)."""
        self.kin.forward(q)
        return self.kin.tip_position()

    def in_carry_zone(self, tip: FloatArray, loaded: bool) -> bool:
        return loaded and bool(tip[2] > self.cart.rim_z_m + self.cart.carry_zone_height_m)

    def _dips(self, tip: FloatArray) -> bool:
        """The tip is below the rim plane over the bowl: from now on the spoon may carry food."""
        return bool(tip[2] < self.cart.rim_z_m) and self.cart.over_bowl(tip)

    # --- lifecycle -------------------------------------------------------------------------------
    def reset(self, q: FloatArray, now: float) -> Verdict:
        """Start at rest at q (6,) [rad]. The verdict is not ok when q itself is not safe (the
        caller must not start: the layer cannot certify any motion from there)."""
        self.timing.reset(q)
        self._reset_hold(q, now)
        self.watchdog.reset(now)
        self._forget_boxes()
        self.mode = Mode.HOLD
        tip = self._tip(np.asarray(q, dtype=np.float64))
        self.loaded = self._dips(tip)
        reason = self._certify_state(self.timing.state)
        if reason:
            return Verdict("certify", False, f"the start configuration is not safe: {reason}")
        return Verdict("reset", True)

    def new_segment(self) -> None:
        self.loaded = False

    # --- a new target ----------------------------------------------------------------------------
    def submit(self, q: object, t_obs: float, now: float) -> Verdict:
        """Validate (and, for a loaded spoon near the carry zone, level) a new target."""
        t0 = time.perf_counter()
        verdict, a = validate_target(q, t_obs, now, self.limits, self.max_age_s)
        t1 = time.perf_counter()
        self.times.validate, self.times.level_ik = t1 - t0, 0.0
        if a is None:
            self.interventions[verdict.stage] += 1
            return verdict
        tip = self._tip(a)
        if (self.loaded or self._dips(tip)) and tip[2] > (
            self.cart.rim_z_m + self.cart.carry_zone_height_m - self.projection_lead_m
        ):
            proj = self.level_ik.project(a)
            self.times.level_ik = time.perf_counter() - t1
            if not proj.ok:
                self.interventions["level_ik"] += 1
                return Verdict("level_ik", False, f"cannot level the spoon at this target: {proj.reason}")
            if proj.changed:
                self.interventions["level_ik"] += 1
                before, after = np.rad2deg(proj.tilt_before_rad), np.rad2deg(proj.tilt_after_rad)
                change = float(np.max(np.abs(proj.q - a)))
                verdict = Verdict("level_ik", False, f"tilt {before:.1f} deg projected to {after:.1f}", change)
                a = np.asarray(proj.q, dtype=np.float64)
        self.watchdog.target_received(now)
        if self.mode is Mode.TRACK:
            self._accept(a, now)
        else:  # resume from a stop: the hold starts where the robot is
            self._accept(a, now, start=self.timing.state.q)
            self.mode = Mode.TRACK
        return verdict

    # --- certification ---------------------------------------------------------------------------
    def _certify_config(self, q: FloatArray, extra_m: float, extra_rad: FloatArray, loaded: bool) -> str:
        """'' when every configuration within ``extra_rad`` (6,) per joint of q, whose points lie
        within ``extra_m`` of q's, is safe; else the reason."""
        if not (
            (q - extra_rad >= self.limits.position_min - POSITION_TOL_RAD).all()
            and (q + extra_rad <= self.limits.position_max + POSITION_TOL_RAD).all()
        ):
            j = int(np.argmax(np.maximum(self.limits.position_min - q, q - self.limits.position_max) + extra_rad))
            return f"joint {j} would pass its position limit"
        hit = self.collision.check(q, extra_m)  # runs forward kinematics at q
        if hit is not None:
            return hit
        tip = self.kin.tip_position()
        out = self.cart.workspace_excess_m(tip) + extra_m
        if out > 0.0:
            return f"the spoon tip would leave the workspace (by up to {out:.3f} m)"
        carry = loaded or self._dips(tip)
        if carry and tip[2] + extra_m > self.cart.rim_z_m + self.cart.carry_zone_height_m:
            # the dish turns by at most the sum of the joint turns
            tilt = self.kin.tilt_rad() + float(np.sum(extra_rad))
            if tilt > self.cart.tilt_max_rad + TILT_TOL_RAD:
                return f"a loaded spoon would tilt up to {np.rad2deg(tilt):.1f} deg in the carry zone"
        return ""

    def _certify_box(self, center: FloatArray, reach: FloatArray, loaded: bool) -> tuple[str, int]:
        """Is every configuration within ``reach`` (6,) per joint of ``center`` safe? ('' or the
        reason, and the number of checks run: 0 when a box certified earlier contains it).

        A check certifies a box: its margins are grown by how far any point of the robot can
        move within the box (the Lipschitz bound), so the whole box is safe, for as long as the
        scene is static. Boxes are kept (``BOX_CACHE`` of them) and a new box inside one of them
        needs no check. Each check certifies a box twice the size asked for (if that passes), so
        the stops of the next ticks, which overlap this one, fall inside it.
        """
        lo, hi = center - reach, center + reach
        n = self._n_boxes
        if n and ((self._box_lo[:n] <= lo).all(axis=1) & (self._box_hi[:n] >= hi).all(axis=1)).any():
            return "", 0
        col = self.collision
        big = 2.0 * reach + BOX_SLACK_RAD
        lip = col.local_lipschitz_m_per_rad(center, big)  # holds in the big box, so in the small one too
        checks = 0
        if self._big_boxes_pass and float(lip @ big) <= col.max_extra_margin_m:
            checks += 1
            if not self._certify_config(center, float(lip @ big), big, loaded):
                self._remember(center - big, center + big)
                return "", checks
            self._big_boxes_pass = False  # near an obstacle: check the box asked for until one passes again
        else:
            self._big_boxes_pass = True
        reason = self._certify_config(center, float(lip @ reach), reach, loaded)
        if not reason:
            self._remember(lo, hi)
        return reason, checks + 1

    def _remember(self, lo: FloatArray, hi: FloatArray) -> None:
        k = self._next_box
        self._box_lo[k], self._box_hi[k] = lo, hi
        self._next_box = (k + 1) % BOX_CACHE
        self._n_boxes = min(self._n_boxes + 1, BOX_CACHE)

    def _forget_boxes(self) -> None:
        """The carry rule changed (a box certified for an empty spoon ignored the tilt bound)."""
        self._n_boxes = 0
        self._next_box = 0

    def _certify_state(self, s: State, prev: State | None = None) -> str:
        """'' when the state, the whole stop from it and (given ``prev``) the tick of motion from
        ``prev`` to it are safe; else the first reason. (The pieces that start the stop are
        grown by that tick's step, which covers it.)

        Coverage: a time interval of the stop is certified by one box around its midpoint: per
        joint, as far as the joint can move in half the interval (|v| h + |a| h^2 / 2 + j h^3 / 6
        from the midpoint's velocity and acceleration, j the jerk limit); see ``_certify_box``.
        An interval whose box fails is bisected until its motion spans less than
        ``sample_spacing_m``; a box that still fails there is a violation. Far from everything
        one box covers a long stop; near the bowl the stop is certified in pieces of a few mm,
        most of them already certified by earlier ticks.
        """
        if (np.abs(s.dq) > self.limits.velocity_max * (1 + LIMIT_REL_TOL)).any():
            return "velocity over its limit"
        if (np.abs(s.ddq) > self.limits.acceleration_max * (1 + LIMIT_REL_TOL)).any():
            return "acceleration over its limit"
        loaded = self.loaded
        lip = self.collision.lipschitz_m_per_rad
        checks = 0
        # the tick of motion that leads to s (each joint moves monotonically in it) is covered by
        # growing the box of the piece that starts the stop by that step
        step = np.zeros(6) if prev is None else np.abs(s.q - prev.q)
        try:
            traj = self.timing.braking_trajectory(s)
        except TimingError as err:
            return str(err)
        T = traj.duration_s
        jmax = self.limits.jerk_max
        max_extra = self.collision.max_extra_margin_m
        stack = [(0.0, T)]
        reason = ""
        while stack:
            a, b = stack.pop()
            half = 0.5 * (b - a)
            mid = traj.state(a + half)
            # within h of the midpoint a joint's acceleration changes by at most j h (the jerk
            # limit), so it moves at most |v| h + |a| h^2 / 2 + j h^3 / 6
            reach = (np.abs(mid.dq) + (0.5 * np.abs(mid.ddq) + jmax * half / 6.0) * half) * half
            if a == 0.0:
                reach = reach + step
            q_mid = mid.q
            extra_m = float(lip @ reach)
            if extra_m <= max_extra:
                if checks > self.max_samples:
                    reason = f"the stop needs more than {self.max_samples} checks to certify"
                    break
                reason, n = self._certify_box(q_mid, reach, loaded)
                checks += n
                if not reason:
                    continue
                if 2.0 * extra_m <= self.sample_spacing_m:
                    break
            stack.append((a + half, b))
            stack.append((a, a + half))
            reason = ""
        self.times.samples = checks
        return reason

    def _certify_from_exact(self, s: State, prev: State) -> str:
        """The fallback certificate, near an obstacle: from the exact clearances at the committed
        state ``prev``, every configuration the robot can reach in the tick to ``s`` and the
        whole stop from ``s`` keeps the margins if the slack exceeds the distance any point can
        travel meanwhile (per joint: the tick's step plus the stop's length, (|v| + a^2/2j) T).
        Coarse but exact: it lets a robot resting a hair above a margin move again (the boxes
        cannot certify any motion closer than half ``sample_spacing_m``), and it never lets it
        cross one. '' when it holds."""
        try:
            traj = self.timing.braking_trajectory(s)
        except TimingError as err:
            return str(err)
        lim = self.limits
        reach = np.abs(s.q - prev.q) + (np.abs(s.dq) + s.ddq**2 / (2.0 * lim.jerk_max)) * traj.duration_s
        col = self.collision
        extra_m = float(col.local_lipschitz_m_per_rad(prev.q, reach) @ reach)
        if not ((prev.q - reach >= lim.position_min).all() and (prev.q + reach <= lim.position_max).all()):
            return "a joint could pass its position limit"
        slack = col.slack_m(prev.q)  # runs forward kinematics at prev.q
        if slack < extra_m:
            return f"only {slack * 1e3:.2f} mm above a margin, the motion may cover {extra_m * 1e3:.2f} mm"
        tip = self.kin.tip_position()
        if self.cart.workspace_excess_m(tip) + extra_m > 0.0:
            return "the spoon tip could leave the workspace"
        loaded = self.loaded or self._dips(tip)
        in_zone = loaded and tip[2] + extra_m > self.cart.rim_z_m + self.cart.carry_zone_height_m
        if in_zone and self.kin.tilt_rad() + float(np.sum(reach)) > self.cart.tilt_max_rad + TILT_TOL_RAD:
            return "a loaded spoon could tilt past the bound in the carry zone"
        return ""

    def _margins(self, q: FloatArray) -> FloatArray:
        """How far q (6,) is inside each constraint (higher is safer; >= 0 satisfied): exact
        clearance past the margins [m], distance inside the workspace [m], carry-tilt room
        [rad] (large outside the carry zone), and the tightest joint's room to its limit [rad]."""
        slack = self.collision.slack_m(q)  # runs forward kinematics at q
        tip = self.kin.tip_position()
        tilt_room = 1.0
        if self.in_carry_zone(tip, self.loaded or self._dips(tip)):
            tilt_room = self.cart.tilt_max_rad - self.kin.tilt_rad()
        joint_room = float(min((q - self.limits.position_min).min(), (self.limits.position_max - q).min()))
        return np.array([slack, -self.cart.workspace_excess_m(tip), tilt_room, joint_room])

    def _moves_away(self, s: State, prev: State) -> bool:
        """Leaving a boundary the robot rests (or creeps) a hair from, where no box can be
        certified (a box grows the margins equally in every direction): accept a step of at most
        ``RESUME_STEP_RAD`` if, for every constraint, the committed state ``prev``, the candidate
        ``s`` and the end of the stop from ``s`` are all inside it and neither of the latter two
        is nearer its boundary than ``prev``. The steps are micrometres to a milliradian, so
        between these configurations a constraint varies only by second-order amounts; within a
        few ticks the robot is far enough from the boundary for the boxes again."""
        try:
            end = self.timing.braking_trajectory(s).end()
        except TimingError:
            return False
        if float(np.max(np.abs(s.q - prev.q))) > RESUME_STEP_RAD:
            return False
        m0 = self._margins(prev.q)
        m1, m2 = self._margins(s.q), self._margins(end)
        return bool((m0 >= 0.0).all() and (m1 >= m0).all() and (m2 >= m0).all())

    # --- one servo tick --------------------------------------------------------------------------
    def _brake(self, reason: str, verdicts: list[Verdict], stage: str, magnitude: float = 0.0) -> None:
        if self.mode is Mode.TRACK:
            self.interventions[stage] += 1
            verdicts.append(Verdict(stage, False, f"braking to a stop: {reason}", magnitude))
            self.brake_reason = reason
        self.mode = Mode.BRAKE

    def step(self, now: float) -> PipelineOutput:
        verdicts: list[Verdict] = []
        action, why = self.watchdog.silence(now)
        if action is Action.STOP:
            self.interventions["watchdog"] += 1
            s = self.timing.state
            return PipelineOutput(s.q, s.dq, s.ddq, True, (Verdict("watchdog", False, why),))
        if action is Action.HOLD and self.mode is Mode.TRACK:
            self._brake(why, verdicts, "watchdog")
        t0 = time.perf_counter()
        if self.mode is Mode.TRACK:
            g, gv = self.goal(now)
            try:
                cand = self.timing.track(g, gv, self._to, self._to - self._from)
            except TimingError as err:
                cand = None
                self._brake(str(err), verdicts, "timing")
            t1 = time.perf_counter()
            self.times.timing = t1 - t0
            if cand is not None:
                reason = self._certify_state(cand, self.timing.state)
                if reason and not self._certify_from_exact(cand, self.timing.state):
                    reason = ""  # the coarser certificate from exact distances holds
                if reason and self._moves_away(cand, self.timing.state):
                    reason = ""  # a hair from a boundary, slowly moving away from it
                self.times.certify = time.perf_counter() - t1
                if reason:
                    self._brake(reason, verdicts, "certify")
                    t0 = time.perf_counter()
                    stop = self._brake_step()
                    self.times.timing += time.perf_counter() - t0
                    if stop is not None and verdicts:
                        change = float(np.max(np.abs(cand.q - stop.q)))
                        verdicts[-1] = Verdict(verdicts[-1].stage, False, verdicts[-1].reason, change)
                    cand = stop
                if cand is None:
                    return self._stop_output(verdicts)
                self.timing.commit(cand)
        elif self.mode is Mode.BRAKE:
            stop = self._brake_step()
            self.times.timing = time.perf_counter() - t0
            if stop is None:
                return self._stop_output(verdicts)
            self.timing.commit(stop)
        s = self.timing.state
        tip = self._tip(s.q)
        if not self.loaded and self._dips(tip):
            self.loaded = True
            self._forget_boxes()
        v = last_line(s.q, s.dq, s.ddq, self.limits)
        if not v.ok:
            self.interventions["last_line"] += 1
            verdicts.append(v)
        return PipelineOutput(s.q.copy(), s.dq.copy(), s.ddq.copy(), not v.ok, tuple(verdicts))

    def _brake_step(self) -> State | None:
        """Follow the certified stop; at rest, hold. None when Ruckig cannot brake (then the robot
        must stop: there is no certified way left)."""
        try:
            s = self.timing.brake()
        except TimingError as err:
            self.brake_reason = str(err)
            return None
        if s.at_rest() and not (np.abs(s.ddq) > 1e-9).any():
            self.mode = Mode.HOLD
            s = State.rest(s.q)
        return s

    def _stop_output(self, verdicts: list[Verdict]) -> PipelineOutput:
        self.interventions["timing"] += 1
        verdicts.append(Verdict("timing", False, f"cannot brake: {self.brake_reason}"))
        s = self.timing.state
        return PipelineOutput(s.q.copy(), s.dq.copy(), s.ddq.copy(), True, tuple(verdicts))
