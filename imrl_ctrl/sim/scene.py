"""The scooping world: UR3e with spoon, table, bowl and food particles, built with MjSpec.

One ``World`` is one MuJoCo model + data. It is deterministic for a seed (same seed, same
particles, same bit-identical trajectory). Physics settings follow DESIGN.md's measurements:
CG solver, tolerance 1e-6, iterations not capped low, stiff contacts (solref 0.005,
solimp 0.95 0.99), implicitfast integration for the stiff joint servos.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import BowlConfig, FoodConfig, SimConfig
from imrl_ctrl.sim.bowls import BowlGeometry, add_bowl_to_body, make_bowl
from imrl_ctrl.sim.foods import Cohesion, ParticleSet, place_particles
from imrl_ctrl.sim.robot import ARM_GEOMS, N_JOINTS, SPOON_GEOMS, RobotModel

ASSET_DIR = Path(__file__).resolve().parent.parent / "assets"
ENV_CONTYPE, ENV_CONAFFINITY = 1, 6
FOOD_CONTYPE, FOOD_CONAFFINITY = 2, 7
_FOOD_SOLREF_TIMECONST_S = 0.005  # stiff contacts; the damping ratio is the food's restitution_damping
_FOOD_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
PARK_Z_M = -0.5  # removed (eaten) particles are parked below the table, out of every contact


@dataclass(frozen=True)
class SceneSpec:
    bowl: BowlConfig
    food: FoodConfig
    fill_fraction: float
    seed: int
    sim: SimConfig


def bowl_origin(sim: SimConfig) -> NDArray[np.float64]:
    """The bowl frame's origin (3,) [m] in the robot base frame: its centre on the table top."""
    bx, by = sim.bowl_position_m
    return np.array([bx, by, sim.table_height_m])


def _look_at_xyaxes(eye: NDArray[np.float64], target: NDArray[np.float64]) -> list[float]:
    """MuJoCo camera xyaxes for a camera at ``eye`` looking at ``target`` with world z up."""
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    x = np.cross(fwd, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    return [*x.tolist(), *y.tolist()]


class World:
    """MuJoCo model and data of one scene, plus the bookkeeping of the food particles."""

    def __init__(self, scene: SceneSpec) -> None:
        self.scene = scene
        self.rng = np.random.default_rng(scene.seed)
        self.bowl: BowlGeometry = make_bowl(scene.bowl)
        self.bowl_origin_m = bowl_origin(scene.sim)
        self.particles: ParticleSet = place_particles(scene.food, self.bowl, scene.fill_fraction, self.rng)
        self.model, self._particle_body, self._particle_geom = self._build()
        self.data = mujoco.MjData(self.model)
        self.robot = RobotModel(self.model)
        n = self.particles.count
        jnt = self.model.body_jntadr
        self._pq = np.array([self.model.jnt_qposadr[jnt[b]] for b in self._particle_body], dtype=np.int64)
        self._pv = np.array([self.model.jnt_dofadr[jnt[b]] for b in self._particle_body], dtype=np.int64)
        self.particle_qpos_index = (self._pq[:, None] + np.arange(3)[None, :]).ravel()
        self._pv_idx = (self._pv[:, None] + np.arange(3)[None, :]).ravel()
        self.active = np.ones(n, dtype=bool)
        masses = self.model.body_mass[self._particle_body].copy()
        self.cohesion = Cohesion(
            scene.food.cohesion_resolved, scene.food.cohesion_range, self.particles.radii_m, masses
        )
        self._geom_kind = self._classify_geoms()
        self.data.qpos[self.particle_qpos_index] = (self.particles.positions_m + self.bowl_origin_m).ravel()
        mujoco.mj_forward(self.model, self.data)
        self.contact_log = ContactLog()

    # --- construction -----------------------------------------------------------------------
    def _build(self) -> tuple[mujoco.MjModel, NDArray[np.int64], NDArray[np.int64]]:
        sim = self.scene.sim
        spec = mujoco.MjSpec.from_file(str(ASSET_DIR / "ur3e.xml"))
        spec.option.timestep = sim.physics_dt_s
        spec.option.solver = mujoco.mjtSolver.mjSOL_CG
        spec.option.tolerance = 1e-6
        spec.option.iterations = 100
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        spec.visual.quality.shadowsize = 0  # else offscreen CPU rendering is 10x slower
        spec.visual.quality.offsamples = 0
        spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
        spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
        wb = spec.worldbody
        wb.add_light(name="top", pos=[0.0, -0.3, 1.2], dir=[0, 0, -1], diffuse=[0.5, 0.5, 0.5], castshadow=False)
        table_z = sim.table_height_m
        wb.add_geom(
            name="table",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.6, 0.6, 0.02],
            pos=[0.0, -0.2, table_z - 0.02],
            rgba=[0.55, 0.42, 0.3, 1.0],
            contype=ENV_CONTYPE,
            conaffinity=ENV_CONAFFINITY,
            friction=[0.8, 0.005, 0.0001],
        )
        bowl_body = wb.add_body(name="bowl", pos=self.bowl_origin_m.tolist())
        add_bowl_to_body(
            bowl_body,
            self.bowl,
            contype=ENV_CONTYPE,
            conaffinity=ENV_CONAFFINITY,
            friction=(0.5, 0.005, 0.0001),
            rgba=self.scene.bowl.color_rgba,
        )
        target = self.bowl_origin_m + np.array([0.0, 0.0, self.bowl.inner_bottom_z_m])
        eye = self.bowl_origin_m + np.array([0.0, -0.28, 0.42])
        wb.add_camera(name="env_cam", pos=eye.tolist(), xyaxes=_look_at_xyaxes(eye, target), fovy=40.0)
        p = self.particles
        solref = [_FOOD_SOLREF_TIMECONST_S, self.scene.food.restitution_damping]
        for i in range(p.count):
            b = wb.add_body(name=f"food_{i}")
            for axis, nm in zip(np.eye(3), "xyz", strict=True):
                b.add_joint(
                    name=f"food_{i}_{nm}",
                    type=mujoco.mjtJoint.mjJNT_SLIDE,
                    axis=axis.tolist(),
                    damping=self.scene.food.joint_damping,
                )
            r = float(p.radii_m[i])
            mass = float(p.density[i] * 4.0 / 3.0 * np.pi * r**3)
            condim = 1 if p.friction[i] == 0.0 else 3
            b.add_geom(
                name=f"food_{i}_geom",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[r, 0, 0],
                mass=mass,
                rgba=p.rgba[i].tolist(),
                contype=FOOD_CONTYPE,
                conaffinity=FOOD_CONAFFINITY,
                condim=condim,
                friction=[float(p.friction[i]), 0.005, 0.0001],
                solref=solref,
                solimp=list(_FOOD_SOLIMP),
                priority=1,
            )
        model = spec.compile()
        body_ids = np.array([model.body(f"food_{i}").id for i in range(p.count)], dtype=np.int64)
        geom_ids = np.array([model.geom(f"food_{i}_geom").id for i in range(p.count)], dtype=np.int64)
        return model, body_ids, geom_ids

    def _classify_geoms(self) -> NDArray[np.int8]:
        """0 other, 1 bowl, 2 table, 3 food, 4 spoon, 5 arm link — for contact bookkeeping."""
        m = self.model
        kind = np.zeros(m.ngeom, dtype=np.int8)
        for g in range(m.ngeom):
            name = m.geom(g).name
            if m.geom_bodyid[g] == m.body("bowl").id:
                kind[g] = 1
            elif name == "table":
                kind[g] = 2
            elif name in SPOON_GEOMS:
                kind[g] = 4
            elif name in ARM_GEOMS:
                kind[g] = 5
        kind[self._particle_geom] = 3
        return kind

    # --- stepping ------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    def step(self) -> None:
        """One physics step: cohesion forces, mj_step, contact bookkeeping."""
        if self.cohesion.strength > 0.0:
            f = self.cohesion.forces(self.particle_positions(), self.active)
            self.data.xfrc_applied[self._particle_body, :3] = f
        mujoco.mj_step(self.model, self.data)
        self.contact_log.update(self.model, self.data, self._geom_kind)

    def settle(self, seconds: float) -> None:
        """Let the food settle with the robot holding its current position."""
        q = self.robot.q(self.data)
        self.robot.set_servo(self.data, q, np.zeros(N_JOINTS))
        for _ in range(round(seconds / self.dt)):
            self.step()

    # --- food ---------------------------------------------------------------------------------------
    @property
    def particle_count(self) -> int:
        return self.particles.count

    def food_geom_ids(self, active: NDArray[np.bool_] | None = None) -> NDArray[np.int64]:
        """Geom ids of the food still in the world (for ground-truth food masks), shape (n_active,).
        ``active``: which particles count, shape (N,) bool (a snapshot's); default the world's now."""
        which = self.active if active is None else active
        return np.asarray(self._particle_geom[which], dtype=np.int64)

    def particle_positions(self) -> NDArray[np.float64]:
        """World positions of every particle (removed ones too), shape (N, 3) [m]."""
        return self.data.qpos[self.particle_qpos_index].reshape(-1, 3).copy()

    def particle_velocities(self) -> NDArray[np.float64]:
        """Shape (N, 3) [m/s]."""
        return self.data.qvel[self._pv_idx].reshape(-1, 3).copy()

    def remove_particles(self, which: NDArray[np.bool_]) -> int:
        """Take particles out of the world (the person ate them): parked below the table with
        no contacts, no gravity and invisible. Returns how many were removed."""
        idx = np.flatnonzero(which & self.active)
        for k, i in enumerate(idx):
            b, g = self._particle_body[i], self._particle_geom[i]
            self.model.geom_contype[g] = 0
            self.model.geom_conaffinity[g] = 0
            self.model.geom_rgba[g, 3] = 0.0
            self.model.body_gravcomp[b] = 1.0
            a = self._pq[i]
            self.data.qpos[a : a + 3] = [2.0 + 0.03 * (k % 30), 0.03 * (k // 30), PARK_Z_M]
            self.data.qvel[self._pv[i] : self._pv[i] + 3] = 0.0
            self.data.xfrc_applied[b] = 0.0
        self.active[idx] = False
        mujoco.mj_forward(self.model, self.data)
        return int(idx.size)

    def dish_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World position (3,) [m] and rotation matrix (3, 3) of the spoon's dish frame."""
        return self.robot.dish_pose(self.data)


class ContactLog:
    """Running maxima of contact events since the last ``reset``: spoon-bowl normal force [N],
    spoon-table force [N], and whether any arm link touched bowl or table."""

    def __init__(self) -> None:
        self._force = np.zeros(6)
        self.reset()

    def reset(self) -> None:
        self.max_spoon_bowl_force_n = 0.0
        self.max_spoon_table_force_n = 0.0
        self.arm_contact = False
        self.arm_contact_geoms: set[tuple[int, int]] = set()
        self.max_force_pair: tuple[int, int] | None = None
        self.max_force_time = 0.0

    def update(self, model: mujoco.MjModel, data: mujoco.MjData, kind: NDArray[np.int8]) -> None:
        n = data.ncon
        if n == 0:
            return
        g = data.contact.geom[:n]
        k1, k2 = kind[g[:, 0]], kind[g[:, 1]]
        lo, hi = np.minimum(k1, k2), np.maximum(k1, k2)
        arm_env = (hi == 5) & ((lo == 1) | (lo == 2))
        if arm_env.any():
            self.arm_contact = True
            for c in np.flatnonzero(arm_env)[:4]:
                self.arm_contact_geoms.add((int(g[c, 0]), int(g[c, 1])))
        for c in np.flatnonzero((hi == 4) & ((lo == 1) | (lo == 2))):
            mujoco.mj_contactForce(model, data, int(c), self._force)
            f = abs(float(self._force[0]))
            if lo[c] == 1:
                if f > self.max_spoon_bowl_force_n:
                    self.max_force_pair = (int(g[c, 0]), int(g[c, 1]))
                    self.max_force_time = float(data.time)
                self.max_spoon_bowl_force_n = max(self.max_spoon_bowl_force_n, f)
            else:
                self.max_spoon_table_force_n = max(self.max_spoon_table_force_n, f)
