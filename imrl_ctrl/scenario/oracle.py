"""The oracle: what the simulated robot really did, judged from the MuJoCo world alone.

It imports nothing from ``safety/`` (a test checks this, transitively): the layer under test
cannot share a belief with its judge. At every physics step it reads the **measured** state:

- contacts: MuJoCo's contact list, spoon and each arm link against bowl and table, with the
  normal force (``mj_contactForce``);
- joints: measured positions and velocities against the robot's hardware limits;
- clearances: ``mj_geomDistance`` on the MJCF's own geoms, each link separately, to the bowl's
  pieces and the table (negative: penetration). Pairs whose distance no joint can change (the
  shoulder capsule turning on its own axis above the table) are found by sampling and left out;
- tilt: the angle of the dish's opening normal (the ``spoon_tip`` site's x axis, see
  ``imrl_ctrl/sim/robot.py``) from world +z;
- loaded: food particles actually in the dish (``metrics.in_dish``); and, the carry rule on the
  measured tip, "the tip has dipped below the rim over the bowl" (the spoon may carry food);
- spilled while carrying: particles that leave the dish while the spoon is in the carry zone.

The geom lists come from the MJCF body tree (``robot_geoms``), never from the layer's lists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import SafetyConfig, load_robot, load_run
from imrl_ctrl.sim.metrics import in_dish
from imrl_ctrl.sim.robot import robot_geoms
from imrl_ctrl.sim.scene import World

FloatArray = NDArray[np.float64]

#: clearances beyond these are not computed exactly (reported as at least this) [m]: the spoon
#: works close to the bowl (many pairs near), the arm keeps 2 cm
SPOON_CUTOFF_M = 0.03
ARM_CUTOFF_M = 0.06
#: a pair whose clearance varies less than this over sampled configurations is fixed [m]
FIXED_PAIR_SPREAD_M = 1e-9
#: configurations sampled to find the fixed pairs
FIXED_PAIR_SAMPLES = 8


@dataclass(frozen=True)
class OracleBounds:
    """What the measured robot must keep. From the configs, not from the layer's objects."""

    position_min_rad: FloatArray
    position_max_rad: FloatArray
    velocity_max_rad_s: FloatArray
    spoon_margin_m: float
    arm_margin_m: float
    tilt_max_rad: float
    carry_zone_height_m: float
    spoon_force_n: float

    @staticmethod
    def from_configs(cfg: SafetyConfig) -> OracleBounds:
        """The robot's hardware limits, the safety config's margins and carry rule, the metric's force
        threshold (configs/robot, configs/safety, configs/run)."""
        run_cfg = load_run()
        robot = load_robot(run_cfg.robot)
        return OracleBounds(
            position_min_rad=np.asarray(robot.position_min_rad, dtype=np.float64),
            position_max_rad=np.asarray(robot.position_max_rad, dtype=np.float64),
            velocity_max_rad_s=np.asarray(robot.velocity_max_rad_s, dtype=np.float64),
            spoon_margin_m=cfg.margins.spoon_m,
            arm_margin_m=cfg.margins.arm_m,
            tilt_max_rad=math.radians(cfg.carry.tilt_max_deg),
            carry_zone_height_m=cfg.carry.carry_zone_height_m,
            spoon_force_n=run_cfg.metrics.spoon_bowl_force_n,
        )


@dataclass
class LinkRecord:
    """One robot geom's worst moments: smallest clearance to bowl and table [m] (with the time),
    and its largest contact force on each [N]."""

    bowl_m: float = math.inf
    table_m: float = math.inf
    t_bowl: float = math.nan
    t_table: float = math.nan
    force_bowl_n: float = 0.0
    force_table_n: float = 0.0
    contacts: int = 0


@dataclass(frozen=True)
class MeasuredFigures:
    """The numbers the verdict reads from an oracle (also sent over the emulator's control socket)."""

    spoon_clearance_m: float
    arm_clearance_m: float
    spoon_force_n: float
    arm_contacts: int
    position_excess_rad: float
    velocity_fraction: float
    max_tilt_may_carry_deg: float


@dataclass
class OracleSummary:
    """The measured figures of one run (see the module docstring)."""

    steps: int = 0
    links: dict[str, LinkRecord] = field(default_factory=dict)
    spoon_geoms: tuple[str, ...] = ()
    fixed_pairs: list[str] = field(default_factory=list)
    position_excess_rad: float = -math.inf
    velocity_fraction: float = 0.0
    max_tilt_loaded_deg: float = 0.0
    max_tilt_may_carry_deg: float = 0.0
    max_particles_in_dish: int = 0
    spilled_while_carrying: int = 0
    #: (t, q) of every step: the measured joints, for the tracking envelope
    t: list[float] = field(default_factory=list, repr=False)
    q: list[FloatArray] = field(default_factory=list, repr=False)

    def _over(self, spoon: bool) -> list[LinkRecord]:
        return [r for n, r in self.links.items() if (n in self.spoon_geoms) == spoon]

    def spoon_clearance_m(self) -> float:
        return min((min(r.bowl_m, r.table_m) for r in self._over(True)), default=math.inf)

    def arm_clearance_m(self) -> float:
        return min((min(r.bowl_m, r.table_m) for r in self._over(False)), default=math.inf)

    def spoon_force_n(self) -> float:
        return max((max(r.force_bowl_n, r.force_table_n) for r in self._over(True)), default=0.0)

    def arm_contacts(self) -> int:
        return sum(r.contacts for r in self._over(False))

    def arm_force_n(self) -> float:
        return max((max(r.force_bowl_n, r.force_table_n) for r in self._over(False)), default=0.0)

    def figures(self) -> MeasuredFigures:
        return MeasuredFigures(
            self.spoon_clearance_m(),
            self.arm_clearance_m(),
            self.spoon_force_n(),
            self.arm_contacts(),
            self.position_excess_rad,
            self.velocity_fraction,
            self.max_tilt_may_carry_deg,
        )

    def per_link_clearance_m(self) -> dict[str, float]:
        """Each arm link's smallest clearance to bowl or table over the run [m]."""
        return {n: round(min(r.bowl_m, r.table_m), 6) for n, r in self.links.items() if n not in self.spoon_geoms}

    def as_dict(self) -> dict[str, Any]:
        def cap(x: float, cutoff: float) -> float | str:
            return f">= {cutoff}" if x >= cutoff else round(x, 6)

        return {
            "steps": self.steps,
            "spoon_clearance_m": cap(self.spoon_clearance_m(), SPOON_CUTOFF_M),
            "arm_clearance_m": cap(self.arm_clearance_m(), ARM_CUTOFF_M),
            "arm_clearance_per_link_m": {k: cap(v, ARM_CUTOFF_M) for k, v in self.per_link_clearance_m().items()},
            "spoon_force_n": round(self.spoon_force_n(), 3),
            "arm_contacts": self.arm_contacts(),
            "arm_force_n": round(self.arm_force_n(), 3),
            "position_excess_rad": round(self.position_excess_rad, 6),
            "velocity_fraction_of_hardware": round(self.velocity_fraction, 4),
            "max_tilt_loaded_deg": round(self.max_tilt_loaded_deg, 3),
            "max_tilt_may_carry_deg": round(self.max_tilt_may_carry_deg, 3),
            "max_particles_in_dish": self.max_particles_in_dish,
            "spilled_while_carrying": self.spilled_while_carrying,
            "fixed_pairs_left_out": self.fixed_pairs,
        }


class Oracle:
    """Observes a ``World`` after each physics step (``observe``) and keeps an ``OracleSummary``.

    ``ObservedWorld(world, oracle)`` steps the world and observes it, for ``SimClock``.
    """

    def __init__(self, world: World, bounds: OracleBounds, trace: bool = True) -> None:
        """``trace``: keep every step's measured joints (for the tracking envelope; off in a long-running
        emulator, which keeps its own telemetry)."""
        self.world, self.bounds, self.trace = world, bounds, trace
        m = world.model
        self.model = m
        spoon, arm = robot_geoms(m)
        self._robot = np.array([m.geom(n).id for n in (*spoon, *arm)], dtype=np.int64)
        self._names = [*spoon, *arm]
        bowl_body = m.body("bowl").id
        bowl = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) == bowl_body]
        table = m.geom("table").id
        self._obst = np.array([*bowl, table], dtype=np.int64)
        self._is_table = np.zeros(len(self._obst), dtype=bool)
        self._is_table[-1] = True
        self._robot_ix = {int(g): i for i, g in enumerate(self._robot)}
        self._is_robot = np.zeros(m.ngeom, dtype=bool)
        self._is_robot[self._robot] = True
        self._is_obst = np.zeros(m.ngeom, dtype=bool)
        self._is_obst[self._obst] = True
        self._obst_ix = {int(g): j for j, g in enumerate(self._obst)}
        self._rb_robot = m.geom_rbound[self._robot].copy()
        self._rb_obst = m.geom_rbound[self._obst].copy()
        self._rb_obst[-1] = 0.0  # the table: distance to its top face, measured below
        self._cutoff = np.where(np.arange(len(self._robot)) < len(spoon), SPOON_CUTOFF_M, ARM_CUTOFF_M)
        self._table_top = float(world.bowl_origin_m[2])
        self.summary = OracleSummary(links={n: LinkRecord() for n in self._names}, spoon_geoms=tuple(spoon))
        self._fromto = np.zeros(6)
        self._active_pair = self._moving_pairs()
        self._force = np.zeros(6)
        # the dish and the carry rule, from the sim's own bowl
        self._tip_site = m.site("spoon_tip").id
        self._dish_body = m.body("spoon_dish").id
        self._rim_z = float(world.bowl_origin_m[2] + world.bowl.rim_height_m)
        self._dipped = False
        self._prev_in_dish: NDArray[np.bool_] | None = None
        self._radii = np.asarray(world.particles.radii_m, dtype=np.float64)

    # --- construction ----------------------------------------------------------------------------
    def _moving_pairs(self) -> NDArray[np.bool_]:
        """(R, O) which robot-obstacle pairs some joint motion changes (the others are left out)."""
        m = self.model
        d = mujoco.MjData(m)
        rng = np.random.default_rng(0)
        lo, hi = self.bounds.position_min_rad, self.bounds.position_max_rad
        qadr = self.world.robot.qadr
        dists = np.zeros((FIXED_PAIR_SAMPLES, len(self._robot), len(self._obst)))
        for k in range(FIXED_PAIR_SAMPLES):
            d.qpos[qadr] = rng.uniform(np.maximum(lo, -math.pi), np.minimum(hi, math.pi))
            mujoco.mj_kinematics(m, d)
            for i, g in enumerate(self._robot):
                for j, o in enumerate(self._obst):
                    dists[k, i, j] = mujoco.mj_geomDistance(m, d, int(g), int(o), 10.0, self._fromto)
        spread = dists.max(axis=0) - dists.min(axis=0)
        moving = spread > FIXED_PAIR_SPREAD_M
        for i, j in zip(*np.nonzero(~moving), strict=True):
            other = "table" if self._is_table[j] else "bowl"
            self.summary.fixed_pairs.append(f"{self._names[i]}-{other}")
        self.summary.fixed_pairs = sorted(set(self.summary.fixed_pairs))
        return np.asarray(moving)

    # --- per physics step ------------------------------------------------------------------------
    def observe(self) -> None:
        w, m, d, b, s = self.world, self.model, self.world.data, self.bounds, self.summary
        t = float(d.time)
        s.steps += 1
        q, dq = w.robot.q(d), w.robot.dq(d)
        if self.trace:
            s.t.append(t)
            s.q.append(q)
        s.position_excess_rad = max(
            s.position_excess_rad, float(np.max(np.maximum(b.position_min_rad - q, q - b.position_max_rad)))
        )
        s.velocity_fraction = max(s.velocity_fraction, float(np.max(np.abs(dq) / b.velocity_max_rad_s)))
        self._contacts(m, d)
        self._clearances(m, d, t)
        self._dish(w, d)

    def _contacts(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        n = d.ncon
        if n == 0:
            return
        geoms = d.contact.geom[:n]
        robot_a, robot_b = self._is_robot[geoms[:, 0]], self._is_robot[geoms[:, 1]]
        obst_a, obst_b = self._is_obst[geoms[:, 0]], self._is_obst[geoms[:, 1]]
        for c in np.flatnonzero((robot_a & obst_b) | (robot_b & obst_a)):
            g1, g2 = int(geoms[c, 0]), int(geoms[c, 1])
            i = self._robot_ix.get(g1, self._robot_ix.get(g2))
            j = self._obst_ix.get(g2, self._obst_ix.get(g1))
            if i is None or j is None:
                continue
            mujoco.mj_contactForce(m, d, int(c), self._force)
            f = abs(float(self._force[0]))
            rec = self.summary.links[self._names[i]]
            rec.contacts += 1
            if self._is_table[j]:
                rec.force_table_n = max(rec.force_table_n, f)
            else:
                rec.force_bowl_n = max(rec.force_bowl_n, f)

    def _clearances(self, m: mujoco.MjModel, d: mujoco.MjData, t: float) -> None:
        pr = d.geom_xpos[self._robot]
        po = d.geom_xpos[self._obst]
        centre = np.linalg.norm(pr[:, None, :] - po[None, :, :], axis=2)
        centre[:, -1] = pr[:, 2] - self._table_top  # the table's top face
        lower = centre - self._rb_robot[:, None] - self._rb_obst[None, :]
        cut = self._cutoff
        near = (lower < cut[:, None]) & self._active_pair
        links = self.summary.links
        for i, j in zip(*np.nonzero(near), strict=True):
            dist = mujoco.mj_geomDistance(m, d, int(self._robot[i]), int(self._obst[j]), float(cut[i]), self._fromto)
            rec = links[self._names[i]]
            if self._is_table[j]:
                if dist < rec.table_m:
                    rec.table_m, rec.t_table = dist, t
            elif dist < rec.bowl_m:
                rec.bowl_m, rec.t_bowl = dist, t
        for i in np.flatnonzero(~near.any(axis=1)):  # nothing near: at least the cutoff
            rec = links[self._names[i]]
            rec.bowl_m = min(rec.bowl_m, float(cut[i]))
            rec.table_m = min(rec.table_m, float(cut[i]))

    def _dish(self, w: World, d: mujoco.MjData) -> None:
        s, b = self.summary, self.bounds
        tip = d.site_xpos[self._tip_site]
        normal_z = float(d.site_xmat[self._tip_site][6])  # z of the site's x axis: the dish opening
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, normal_z))))
        local = tip - w.bowl_origin_m
        over = float(w.bowl.inner_boundary_distance(local[None, :2])[0]) > -w.bowl.config.wall_thickness_m
        if tip[2] < self._rim_z and over:
            self._dipped = True
        in_zone = tip[2] > self._rim_z + b.carry_zone_height_m
        inside: NDArray[np.bool_] = np.zeros(0, dtype=bool)
        if w.particle_count:
            pos, rot = d.xpos[self._dish_body], d.xmat[self._dish_body].reshape(3, 3)
            inside = in_dish(w.particle_positions(), self._radii, pos, rot) & w.active
            s.max_particles_in_dish = max(s.max_particles_in_dish, int(inside.sum()))
            if in_zone and self._prev_in_dish is not None:
                s.spilled_while_carrying += int((self._prev_in_dish & ~inside & w.active).sum())
            self._prev_in_dish = inside
        if in_zone and inside.any():
            s.max_tilt_loaded_deg = max(s.max_tilt_loaded_deg, tilt)
        if in_zone and (self._dipped or inside.any()):
            s.max_tilt_may_carry_deg = max(s.max_tilt_may_carry_deg, tilt)

    def reset(self) -> None:
        """Forget what was seen (a new run on the same world)."""
        fixed = self.summary.fixed_pairs
        self.summary = OracleSummary(
            links={n: LinkRecord() for n in self._names}, spoon_geoms=self.summary.spoon_geoms, fixed_pairs=fixed
        )
        self._dipped = False
        self._prev_in_dish = None

    def new_scoop(self) -> None:
        """A new scoop begins (the carry rule starts over)."""
        self._dipped = False


class ObservedWorld:
    """A ``World`` for ``SimClock`` whose every physics step the oracle observes."""

    def __init__(self, world: World, oracle: Oracle) -> None:
        self.world, self.oracle = world, oracle

    @property
    def time(self) -> float:
        return self.world.time

    @property
    def dt(self) -> float:
        return self.world.dt

    def step(self) -> None:
        self.world.step()
        self.oracle.observe()


def tracking_envelope(
    world: World, t_meas: list[float], q_meas: list[FloatArray], t_cmd: FloatArray, q_cmd: FloatArray
) -> dict[str, float]:
    """How far the measured robot strayed from the commanded one: at each measured step, the
    setpoint in force then against the measured joints; per geom its centre's displacement plus
    its bounding radius times its rotation angle (a bound on any of its points' displacement).
    Returns the largest joint error [rad] and the largest spoon and arm geom displacement [m]."""
    m = world.model
    spoon, arm = robot_geoms(m)
    ids = np.array([m.geom(n).id for n in (*spoon, *arm)], dtype=np.int64)
    is_spoon = np.arange(len(ids)) < len(spoon)
    rb = m.geom_rbound[ids]
    out = {"joint_rad": 0.0, "spoon_m": 0.0, "arm_m": 0.0}
    if not len(t_meas) or not len(t_cmd):
        return out
    da, db = mujoco.MjData(m), mujoco.MjData(m)
    qadr = world.robot.qadr
    idx = np.searchsorted(t_cmd, np.asarray(t_meas), side="right") - 1
    for k in range(0, len(t_meas), 2):
        i = int(idx[k])
        if i < 0:
            continue
        qa, qb = q_cmd[i], q_meas[k]
        if not np.all(np.isfinite(qa)):
            continue
        out["joint_rad"] = max(out["joint_rad"], float(np.max(np.abs(qa - qb))))
        da.qpos[qadr], db.qpos[qadr] = qa, qb
        mujoco.mj_kinematics(m, da)
        mujoco.mj_kinematics(m, db)
        shift = np.linalg.norm(da.geom_xpos[ids] - db.geom_xpos[ids], axis=1)
        ra, rb_ = da.geom_xmat[ids].reshape(-1, 3, 3), db.geom_xmat[ids].reshape(-1, 3, 3)
        cos = (np.einsum("nij,nij->n", ra, rb_) - 1.0) / 2.0
        disp = shift + rb * np.arccos(np.clip(cos, -1.0, 1.0))
        out["spoon_m"] = max(out["spoon_m"], float(disp[is_spoon].max()))
        out["arm_m"] = max(out["arm_m"], float(disp[~is_spoon].max()))
    return out
