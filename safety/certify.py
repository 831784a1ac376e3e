"""Certification: is a motion (a state and the jerk-limited stop from it, or a stretch of setpoints)
safe against the joint limits, the workspace, the carry-zone tilt bound and the clearance margins?

Every check returns one ``Certificate(ok, rule, reason)``: ``rule`` names the certificate that
decided (``box`` for the Lipschitz boxes, ``exact`` for the exact-distance fallback, ``away`` for the
leave-a-boundary rule, ``limits`` for velocity/acceleration/position limits), ``reason`` why it
failed. The caller decides what a failure means (the planner commits only certified segments).

Forward kinematics runs in the collision model's private ``Kinematics`` (``CollisionModel.check``,
``slack_m`` and ``local_lipschitz_m_per_rad`` run it); every tip or tilt read here follows the call
that ran it at that configuration, and nothing else shares that ``Kinematics``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safety.collision import CollisionModel
from safety.kinematics import Kinematics
from safety.limits import CartesianLimits, JointLimits
from safety.timing import BrakingTrajectory, State, TimingError

FloatArray = NDArray[np.float64]

#: numerical tolerances: relative on velocity and acceleration, absolute on position [rad], tilt [rad]
LIMIT_REL_TOL = 1e-6
POSITION_TOL_RAD = 1e-9
TILT_TOL_RAD = 1e-6
#: certified joint-space boxes kept for reuse, and the slack [rad] added to each box checked
BOX_CACHE = 48
BOX_SLACK_RAD = 1e-3
#: the largest first step [rad] accepted by the resume-away-from-a-boundary rule
RESUME_STEP_RAD = 1e-3


@dataclass(frozen=True)
class Certificate:
    """``ok``: certified; ``rule``: which certificate decided; ``reason``: why not (empty when ok);
    ``checks``: configurations checked to decide."""

    ok: bool
    rule: str
    reason: str = ""
    checks: int = 0


class Certifier:
    """The checks of one scene (robot model, bowl mesh, table) against one set of limits, with a
    cache of certified joint-space boxes (each remembers whether it was certified for a loaded
    spoon: such a box also satisfied the tilt bound, so it serves either)."""

    def __init__(
        self,
        limits: JointLimits,
        cartesian: CartesianLimits,
        kinematics: Kinematics,
        collision: CollisionModel,
        braking: Callable[[State], BrakingTrajectory],
        *,
        sample_spacing_m: float,
        max_samples: int,
    ) -> None:
        self.limits, self.cart, self.kin, self.collision = limits, cartesian, kinematics, collision
        self.braking = braking
        self.sample_spacing_m = sample_spacing_m
        self.max_samples = max_samples
        self._box_lo = np.zeros((BOX_CACHE, 6))
        self._box_hi = np.zeros((BOX_CACHE, 6))
        self._box_loaded = np.zeros(BOX_CACHE, dtype=bool)
        self._n_boxes = 0
        self._next_box = 0
        self._big_boxes_pass = True

    # --- the carry rule --------------------------------------------------------------------------
    def dips(self, tip: FloatArray) -> bool:
        """The tip (3,) is below the rim plane over the bowl: from then on the spoon may carry food."""
        return bool(tip[2] < self.cart.rim_z_m) and self.cart.over_bowl(tip)

    def tip(self, q: FloatArray) -> FloatArray:
        """Spoon tip position (3,) [m] at q (6,) (runs forward kinematics)."""
        self.kin.forward(q)
        return self.kin.tip_position()

    def in_carry_zone(self, tip: FloatArray, loaded: bool) -> bool:
        return loaded and bool(tip[2] > self.cart.rim_z_m + self.cart.carry_zone_height_m)

    # --- one box of configurations ---------------------------------------------------------------
    def config(self, q: FloatArray, extra_m: float, extra_rad: FloatArray, loaded: bool) -> str:
        """'' when every configuration within ``extra_rad`` (6,) per joint of q, whose points lie
        within ``extra_m`` of q's, is safe; else the reason."""
        lim = self.limits
        if not (
            (q - extra_rad >= lim.position_min - POSITION_TOL_RAD).all()
            and (q + extra_rad <= lim.position_max + POSITION_TOL_RAD).all()
        ):
            j = int(np.argmax(np.maximum(lim.position_min - q, q - lim.position_max) + extra_rad))
            return f"joint {j} would pass its position limit"
        hit = self.collision.check(q, extra_m)  # runs forward kinematics at q
        if hit is not None:
            return hit
        tip = self.kin.tip_position()
        out = self.cart.workspace_excess_m(tip) + extra_m
        if out > 0.0:
            return f"the spoon tip would leave the workspace (by up to {out:.3f} m)"
        carry = loaded or self.dips(tip)
        if carry and tip[2] + extra_m > self.cart.rim_z_m + self.cart.carry_zone_height_m:
            tilt = self.kin.tilt_rad() + float(np.sum(extra_rad))  # the dish turns by at most the joints' sum
            if tilt > self.cart.tilt_max_rad + TILT_TOL_RAD:
                return f"a loaded spoon would tilt up to {np.rad2deg(tilt):.1f} deg in the carry zone"
        return ""

    def box(self, center: FloatArray, reach: FloatArray, loaded: bool) -> tuple[str, int]:
        """Is every configuration within ``reach`` (6,) per joint of ``center`` safe? ('' or the
        reason, and the checks run: 0 when a box certified earlier contains it).

        A check certifies a box: its margins are grown by how far any point of the robot can move
        within the box (the Lipschitz bound), so the whole box is safe while the scene is static.
        Each check certifies a box twice the size asked for (if that passes), so the motions that
        follow, which overlap this one, fall inside it.
        """
        lo, hi = center - reach, center + reach
        n = self._n_boxes
        if n:
            inside = (self._box_lo[:n] <= lo).all(axis=1) & (self._box_hi[:n] >= hi).all(axis=1)
            if loaded:
                inside &= self._box_loaded[:n]
            if inside.any():
                return "", 0
        col = self.collision
        big = 2.0 * reach + BOX_SLACK_RAD
        lip = col.local_lipschitz_m_per_rad(center, big)  # holds in the big box, so in the small one too
        checks = 0
        if self._big_boxes_pass and float(lip @ big) <= col.max_extra_margin_m:
            checks += 1
            if not self.config(center, float(lip @ big), big, loaded):
                self._remember(center - big, center + big, loaded)
                return "", checks
            self._big_boxes_pass = False  # near an obstacle: check the box asked for until one passes again
        else:
            self._big_boxes_pass = True
        reason = self.config(center, float(lip @ reach), reach, loaded)
        if not reason:
            self._remember(lo, hi, loaded)
        return reason, checks + 1

    def _remember(self, lo: FloatArray, hi: FloatArray, loaded: bool) -> None:
        k = self._next_box
        self._box_lo[k], self._box_hi[k], self._box_loaded[k] = lo, hi, loaded
        self._next_box = (k + 1) % BOX_CACHE
        self._n_boxes = min(self._n_boxes + 1, BOX_CACHE)

    def forget(self) -> None:
        """Drop every certified box (a new scene, or a reset)."""
        self._n_boxes = 0
        self._next_box = 0

    # --- a stretch of setpoints ------------------------------------------------------------------
    def path(self, q: FloatArray, loaded: bool, slack_rad: FloatArray) -> Certificate:
        """Every configuration the robot passes through along the setpoints ``q`` (n, 6) (consecutive
        servo setpoints, each joint monotonic between two of them up to ``slack_rad`` (6,)) is safe.
        Boxes over runs of setpoints, bisected where one fails down to ``sample_spacing_m`` of motion."""
        lip = self.collision.lipschitz_m_per_rad
        stack = [(0, q.shape[0] - 1)]
        checks = 0
        while stack:
            a, b = stack.pop()
            part = q[a : b + 1]
            lo, hi = part.min(axis=0), part.max(axis=0)
            reach = 0.5 * (hi - lo) + slack_rad
            extra_m = float(lip @ reach)
            if extra_m <= self.collision.max_extra_margin_m:
                if checks > self.max_samples:
                    return Certificate(False, "box", f"the path needs more than {self.max_samples} checks", checks)
                reason, n = self.box(0.5 * (lo + hi), reach, loaded)
                checks += n
                if not reason:
                    continue
                if b - a <= 1 or 2.0 * extra_m <= self.sample_spacing_m:
                    return Certificate(False, "box", reason, checks)
            if b - a <= 1:
                return Certificate(False, "box", "one servo step moves too far to certify", checks)
            m = (a + b) // 2
            stack.append((m, b))
            stack.append((a, m))
        return Certificate(True, "box", "", checks)

    # --- a state and its stop --------------------------------------------------------------------
    def state(self, s: State, loaded: bool, prev: State | None = None) -> Certificate:
        """The state, the whole stop from it and (given ``prev``) the tick of motion from ``prev``
        to it are safe. (The pieces that start the stop are grown by that tick's step.)

        A time interval of the stop is certified by one box around its midpoint: per joint, as far
        as the joint can move in half the interval (|v| h + |a| h^2 / 2 + j h^3 / 6). An interval
        whose box fails is bisected until its motion spans less than ``sample_spacing_m``."""
        lim = self.limits
        if (np.abs(s.dq) > lim.velocity_max * (1 + LIMIT_REL_TOL)).any():
            return Certificate(False, "limits", "velocity over its limit")
        if (np.abs(s.ddq) > lim.acceleration_max * (1 + LIMIT_REL_TOL)).any():
            return Certificate(False, "limits", "acceleration over its limit")
        lip = self.collision.lipschitz_m_per_rad
        step = np.zeros(6) if prev is None else np.abs(s.q - prev.q)
        try:
            traj = self.braking(s)
        except TimingError as err:
            return Certificate(False, "timing", str(err))
        jmax = lim.jerk_max
        max_extra = self.collision.max_extra_margin_m
        stack = [(0.0, traj.duration_s)]
        checks = 0
        while stack:
            a, b = stack.pop()
            half = 0.5 * (b - a)
            mid = traj.state(a + half)
            reach = (np.abs(mid.dq) + (0.5 * np.abs(mid.ddq) + jmax * half / 6.0) * half) * half
            if a == 0.0:
                reach = reach + step
            extra_m = float(lip @ reach)
            if extra_m <= max_extra:
                if checks > self.max_samples:
                    return Certificate(False, "box", f"the stop needs more than {self.max_samples} checks", checks)
                reason, n = self.box(mid.q, reach, loaded)
                checks += n
                if not reason:
                    continue
                if 2.0 * extra_m <= self.sample_spacing_m:
                    return Certificate(False, "box", reason, checks)
            stack.append((a + half, b))
            stack.append((a, a + half))
        return Certificate(True, "box", "", checks)

    def exact(self, s: State, prev: State, loaded: bool) -> Certificate:
        """The fallback near an obstacle: from the exact clearances at ``prev``, every configuration
        reachable in the tick to ``s`` and the whole stop from ``s`` keeps the margins if the slack
        exceeds how far any point can travel meanwhile (per joint: the tick's step plus the stop's
        length, (|v| + a^2/2j) T). Coarse but exact: a robot resting a hair above a margin can move."""
        try:
            traj = self.braking(s)
        except TimingError as err:
            return Certificate(False, "timing", str(err))
        lim = self.limits
        reach = np.abs(s.q - prev.q) + (np.abs(s.dq) + s.ddq**2 / (2.0 * lim.jerk_max)) * traj.duration_s
        col = self.collision
        extra_m = float(col.local_lipschitz_m_per_rad(prev.q, reach) @ reach)
        if not ((prev.q - reach >= lim.position_min).all() and (prev.q + reach <= lim.position_max).all()):
            return Certificate(False, "exact", "a joint could pass its position limit")
        slack = col.slack_m(prev.q)  # runs forward kinematics at prev.q
        if slack < extra_m:
            why = f"only {slack * 1e3:.2f} mm above a margin, the motion may cover {extra_m * 1e3:.2f} mm"
            return Certificate(False, "exact", why)
        tip = self.kin.tip_position()
        if self.cart.workspace_excess_m(tip) + extra_m > 0.0:
            return Certificate(False, "exact", "the spoon tip could leave the workspace")
        carry = loaded or self.dips(tip)
        in_zone = carry and tip[2] + extra_m > self.cart.rim_z_m + self.cart.carry_zone_height_m
        if in_zone and self.kin.tilt_rad() + float(np.sum(reach)) > self.cart.tilt_max_rad + TILT_TOL_RAD:
            return Certificate(False, "exact", "a loaded spoon could tilt past the bound in the carry zone")
        return Certificate(True, "exact")

    def margins(self, q: FloatArray, loaded: bool) -> FloatArray:
        """How far q (6,) is inside each constraint (>= 0 satisfied): exact clearance past the
        margins [m], distance inside the workspace [m], carry-tilt room [rad] (1 outside the carry
        zone), and the tightest joint's room to its limit [rad]."""
        slack = self.collision.slack_m(q)  # runs forward kinematics at q
        tip = self.kin.tip_position()
        tilt_room = 1.0
        if self.in_carry_zone(tip, loaded or self.dips(tip)):
            tilt_room = self.cart.tilt_max_rad - self.kin.tilt_rad()
        lim = self.limits
        joint_room = float(min((q - lim.position_min).min(), (lim.position_max - q).min()))
        return np.array([slack, -self.cart.workspace_excess_m(tip), tilt_room, joint_room])

    def moves_away(self, s: State, prev: State, loaded: bool) -> Certificate:
        """Leaving a boundary the robot rests (or creeps) a hair from, where no box can be certified:
        accept a step of at most ``RESUME_STEP_RAD`` if, for every constraint, ``prev``, ``s`` and the
        end of the stop from ``s`` are all inside it and neither of the latter two is nearer its
        boundary than ``prev`` (second-order small steps; within a few ticks the boxes take over)."""
        if float(np.max(np.abs(s.q - prev.q))) > RESUME_STEP_RAD:
            return Certificate(False, "away", "the step is too long for the leave-a-boundary rule")
        try:
            end = self.braking(s).end()
        except TimingError as err:
            return Certificate(False, "timing", str(err))
        m0 = self.margins(prev.q, loaded)
        m1, m2 = self.margins(s.q, loaded), self.margins(end, loaded)
        ok = bool((m0 >= 0.0).all() and (m1 >= m0).all() and (m2 >= m0).all())
        return Certificate(ok, "away", "" if ok else "the step does not lead away from the boundary")

    def step(self, s: State, prev: State, loaded: bool) -> Certificate:
        """One tick of motion from ``prev`` to ``s`` and the stop from ``s``: the boxes, else the exact
        fallback, else the leave-a-boundary rule (the per-tick certificate)."""
        c = self.state(s, loaded, prev)
        if c.ok or c.rule == "limits":
            return c
        for alt in (self.exact(s, prev, loaded), self.moves_away(s, prev, loaded)):
            if alt.ok:
                return Certificate(True, alt.rule, "", c.checks)
        return c
