"""Scoop and run metrics, as the IMRL paper defines them.

Per scoop (read after the lift and a hold, with the spoon still):
- scooped: particles resting in the spoon's dish, as a count and as a fraction of the bowl's
  volume (each particle stands for its share of the initially filled volume);
- spilled: particles that left the bowl during the scoop and are not in the spoon;
- collision: spoon-bowl normal force above a threshold, or any arm-link contact with the
  bowl or the table;
- success: scooped >= ``min_amount_particles``, no spillage, no collision.
Per run: SUR (success rate), SFR (spillage-or-failure rate: scoops that spilled or scooped
less than the minimum), collision rate, and AFS (amount of food scooped over the run's
sequential scoops from one bowl, without refilling, as a fraction of the bowl's volume).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import MetricsConfig
from imrl_ctrl.sim.bowls import BowlGeometry
from imrl_ctrl.sim.robot import SPOON_DISH_MAX_M, SPOON_DISH_MIN_M

#: a particle "rests" in the spoon when it moves slower than this relative to the world (the spoon is held still)
RESTING_SPEED_M_S = 0.05


def in_dish(
    positions_m: NDArray[np.float64],
    radii_m: NDArray[np.float64],
    dish_pos_m: NDArray[np.float64],
    dish_rot: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Particles whose centre lies over the dish floor (within half a radius of the walls), no
    higher than two diameters over the floor (heaped food counts). positions (N, 3) world [m],
    radii (N,) [m]; dish frame at dish_pos_m (3,) with rotation dish_rot (3, 3)."""
    local = (positions_m - dish_pos_m) @ dish_rot
    r = radii_m
    lo, hi = SPOON_DISH_MIN_M, SPOON_DISH_MAX_M
    over = (
        (local[:, 1] >= lo[1] - 0.5 * r)
        & (local[:, 1] <= hi[1] + 0.5 * r)
        & (local[:, 2] >= lo[2] - 0.5 * r)
        & (local[:, 2] <= hi[2] + 0.5 * r)
    )
    height = (local[:, 0] >= lo[0] - 0.5 * r) & (local[:, 0] <= lo[0] + 4.0 * r)
    return np.asarray(over & height)


def in_spoon(
    positions_m: NDArray[np.float64],
    velocities_m_s: NDArray[np.float64],
    radii_m: NDArray[np.float64],
    dish_pos_m: NDArray[np.float64],
    dish_rot: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Particles resting in the dish: ``in_dish`` and slower than ``RESTING_SPEED_M_S`` (the spoon
    is held still when this is read). velocities (N, 3) world [m/s]."""
    resting = np.linalg.norm(velocities_m_s, axis=1) < RESTING_SPEED_M_S
    return in_dish(positions_m, radii_m, dish_pos_m, dish_rot) & resting


def in_bowl(
    positions_m: NDArray[np.float64],
    radii_m: NDArray[np.float64],
    bowl: BowlGeometry,
    bowl_origin_m: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Particles over the bowl's footprint (inside its outer wall, the rim included) and above the table."""
    local = positions_m - bowl_origin_m
    horiz = bowl.inner_boundary_distance(local[:, :2]) > -(bowl.config.wall_thickness_m + radii_m)
    return horiz & (local[:, 2] > -0.01)


FALLBACK_PHASE = "fallback"  # a learned policy's targets on its fallback scoop (bc.model.fallback_scoop)


@dataclass(frozen=True)
class ScoopResult:
    index: int
    scooped_count: int
    scooped_fraction: float
    spilled_count: int
    spill: bool
    enough: bool
    completed: bool
    max_spoon_bowl_force_n: float
    arm_contact: bool
    collision: bool
    success: bool
    outcome: str
    duration_s: float
    policy_phase: str  # the phase of the scoop's last target: FALLBACK_PHASE where a learned policy fell back

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def score_scoop(
    index: int,
    *,
    scooped: NDArray[np.bool_],
    outside_bowl: NDArray[np.bool_],
    outside_before: NDArray[np.bool_],
    volume_each_m3: float,
    bowl_volume_m3: float,
    max_spoon_bowl_force_n: float,
    arm_contact: bool,
    cfg: MetricsConfig,
    duration_s: float,
    policy_phase: str = "",
    completed: bool = True,
) -> ScoopResult:
    """Score one scoop from per-particle masks (N,) bool: in the spoon now, outside the bowl now,
    outside the bowl at the scoop's start (those do not count as this scoop's spillage)."""
    n_scooped = int(scooped.sum())
    spilled = int((outside_bowl & ~outside_before & ~scooped).sum())
    force_hit = max_spoon_bowl_force_n > cfg.spoon_bowl_force_n
    collision = force_hit or arm_contact
    enough = n_scooped >= cfg.min_amount_particles
    spill = spilled >= cfg.spill_min_particles
    success = completed and enough and not spill and not collision
    if not completed:
        outcome = "incomplete"
    elif collision:
        outcome = "collision_arm" if arm_contact else "collision_spoon"
    elif spill:
        outcome = "spilled"
    elif not enough:
        outcome = "too_little"
    else:
        outcome = "success"
    return ScoopResult(
        index=index,
        scooped_count=n_scooped,
        scooped_fraction=n_scooped * volume_each_m3 / bowl_volume_m3,
        spilled_count=spilled,
        spill=bool(spill),
        enough=bool(enough),
        completed=bool(completed),
        max_spoon_bowl_force_n=float(max_spoon_bowl_force_n),
        arm_contact=bool(arm_contact),
        collision=bool(collision),
        success=bool(success),
        outcome=outcome,
        duration_s=float(duration_s),
        policy_phase=policy_phase,
    )


@dataclass(frozen=True)
class RunMetrics:
    scoops: int
    sur: float
    sfr: float
    collision_rate: float
    afs: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarize(results: list[ScoopResult]) -> RunMetrics:
    """SUR, SFR, collision rate over the scoops; AFS = total scooped fraction of the bowl's volume."""
    n = len(results)
    if n == 0:
        raise ValueError("no scoops to summarize")
    sur = sum(r.success for r in results) / n
    sfr = sum(r.spill or not r.enough or not r.completed for r in results) / n
    col = sum(r.collision for r in results) / n
    afs = sum(r.scooped_fraction for r in results)
    return RunMetrics(scoops=n, sur=sur, sfr=sfr, collision_rate=col, afs=afs)


class ScoopJudge:
    """Scores the scoops on a world: ``World``, the realtime executor's ``RemoteWorld``, or the
    emulator's (``imrl-ursim``), anything with the particles, the bowl, the dish pose and the
    contact log. ``begin()`` at a scoop's start, ``end()`` after the hold (the spoon still); then
    ``eat()`` takes the scooped particles out of the world (the person ate them)."""

    def __init__(self, io: Any, cfg: MetricsConfig) -> None:
        self.io, self.cfg = io, cfg
        self._outside0: NDArray[np.bool_] | None = None
        self._t0 = 0.0
        self._scooped: NDArray[np.bool_] | None = None

    def _outside(self, pos: NDArray[np.float64]) -> NDArray[np.bool_]:
        io = self.io
        out: NDArray[np.bool_] = ~in_bowl(pos, io.particles.radii_m, io.bowl, io.bowl_origin_m) & io.active
        return out

    def begin(self) -> None:
        self._outside0 = self._outside(self.io.particle_positions())
        self.io.contact_log.reset()
        self._t0 = float(self.io.time)

    def end(self, index: int, *, completed: bool, policy_phase: str = "") -> ScoopResult:
        if self._outside0 is None:
            raise RuntimeError("ScoopJudge.end() without begin(): the scoop's start was not seen")
        io = self.io
        pos, vel = io.particle_positions(), io.particle_velocities()
        dish_p, dish_R = io.dish_pose()
        scooped = in_spoon(pos, vel, io.particles.radii_m, dish_p, dish_R) & io.active
        log = io.contact_log
        res = score_scoop(
            index,
            scooped=scooped,
            outside_bowl=self._outside(pos),
            outside_before=self._outside0,
            volume_each_m3=io.particles.volume_each_m3,
            bowl_volume_m3=io.bowl.volume_m3,
            max_spoon_bowl_force_n=log.max_spoon_bowl_force_n,
            arm_contact=log.arm_contact,
            cfg=self.cfg,
            duration_s=float(io.time) - self._t0,
            policy_phase=policy_phase,
            completed=completed,
        )
        self._outside0, self._scooped = None, scooped
        return res

    def eat(self) -> int:
        """Remove the last scored scoop's particles from the world; how many."""
        if self._scooped is None:
            return 0
        n = int(self.io.remove_particles(self._scooped))
        self._scooped = None
        return n
