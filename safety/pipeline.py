"""The ordered chain from a policy's joint target to a servo setpoint; each stage gives a verdict.

Stages here: (1) validation of the target, (3) time parameterization by the tracking filter,
(5) a last-line check of the setpoint. The level-spoon projection (2) and the clearance
certification (4) slot in between.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safety.limits import JointLimits
from safety.tracking import TrackingFilter

FloatArray = NDArray[np.float64]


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
    last-line check refused it (the caller must stop the robot)."""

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
    if not np.all(np.isfinite(a)):
        return Verdict("validate", False, "target is not finite (NaN or inf)"), None
    age = now - t_obs
    if not np.isfinite(age) or age > max_age_s:
        return Verdict("validate", False, f"target is {age:.3f} s old (max {max_age_s} s)", float(age)), None
    lo, hi = limits.position_min, limits.position_max
    if np.any(a < lo) or np.any(a > hi):
        over = float(np.max(np.maximum(lo - a, a - hi)))
        j = int(np.argmax(np.maximum(lo - a, a - hi)))
        return Verdict("validate", False, f"joint {j} target outside position limits by {over:.3f} rad", over), None
    return Verdict("validate", True), a


class MinimalPipeline:
    """Validate -> first-order hold + tracking filter -> last-line check, one ``step`` per servo tick.

    Rejected targets are dropped: the goal stays the last safe target (the robot holds there).
    """

    def __init__(self, limits: JointLimits, servo_dt_s: float, hold_period_s: float, max_target_age_s: float) -> None:
        self.limits = limits
        self.dt = servo_dt_s
        self.hold_period_s = hold_period_s
        self.max_age_s = max_target_age_s
        self.filter = TrackingFilter(limits, np.zeros(6), servo_dt_s)
        self._from = np.zeros(6)
        self._to = np.zeros(6)
        self._t_start = 0.0

    def reset(self, q: FloatArray, now: float) -> None:
        """Start at rest at q (6,) [rad], holding it."""
        self.filter.reset(q)
        self._from = np.array(q, dtype=np.float64)
        self._to = self._from.copy()
        self._t_start = now

    def goal(self, now: float) -> tuple[FloatArray, FloatArray]:
        """The first-order hold goal at ``now``: position (6,) [rad] and its velocity (6,) [rad/s]."""
        s = (now - self._t_start) / self.hold_period_s
        if s >= 1.0:
            return self._to, np.zeros(6)
        s = max(s, 0.0)
        return self._from + s * (self._to - self._from), (self._to - self._from) / self.hold_period_s

    def submit(self, q: object, t_obs: float, now: float) -> Verdict:
        """Offer a new target; on acceptance the goal moves to it over one hold period."""
        verdict, a = validate_target(q, t_obs, now, self.limits, self.max_age_s)
        if a is not None:
            self._from, _ = self.goal(now)
            self._to = a
            self._t_start = now
        return verdict

    def step(self, now: float) -> PipelineOutput:
        g, gv = self.goal(now)
        self.filter.step(g, gv)
        q, dq, ddq = self.filter.q.copy(), self.filter.dq.copy(), self.filter.ddq.copy()
        verdicts: list[Verdict] = []
        bad = not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)))
        if bad:
            verdicts.append(Verdict("last_line", False, "setpoint is not finite"))
        elif not self.limits.within_position(q, tol=1e-9):
            verdicts.append(Verdict("last_line", False, "setpoint outside position limits"))
            bad = True
        elif np.any(np.abs(dq) > self.limits.velocity_max + 1e-9):
            verdicts.append(Verdict("last_line", False, "setpoint velocity over its limit"))
            bad = True
        return PipelineOutput(q, dq, ddq, bad, tuple(verdicts))
