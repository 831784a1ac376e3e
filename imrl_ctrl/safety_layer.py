"""Builds the safety pipeline for a scene: the composition root of ``safety/`` (which imports
nothing of ``imrl_ctrl``). The bowl is handed on as the same generated mesh the sim uses.

``LayerMutation`` breaks one part on purpose as the composition builds it: the mutants of
``imrl-safety-check --mutants`` are made here, by the same code as the real layer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from pydantic import BaseModel

from imrl_ctrl.config import RobotConfig, SafetyConfig, load_safety_choice
from imrl_ctrl.sim.bowls import BowlGeometry
from imrl_ctrl.sim.scene import ASSET_DIR
from safety.collision import CollisionModel
from safety.kinematics import Kinematics
from safety.level_ik import LevelSpoonIK
from safety.limits import CartesianLimits, JointLimits
from safety.pipeline import MinimalPipeline, SafetyPipeline
from safety.timing import BrakingTrajectory, State
from safety.watchdog import Watchdog

ROBOT_MJCF = ASSET_DIR / "ur3e.xml"


@dataclass(frozen=True)
class LayerMutation:
    """One part of the layer broken on purpose (mutation testing). Unset fields build as usual.

    Attributes:
        name: what is broken, e.g. ``"margins 0"``.
        config: nested updates of the safety config, applied without validation, e.g.
            ``{"margins": {"spoon_m": 0.0}}``.
        bowl_offset_m: the bowl mesh the layer sees, shifted by this (3,) [m].
        spoon_bodies: the bodies whose geoms the collision model takes as the spoon.
        arm_geoms: the arm link geoms the collision model checks.
        radius_scale: (geom name, factor): that geom's radius in the collision model scaled.
        braking_check: False: the certifier assumes the robot stops on the spot (no stop checked).
        watchdog: False: the watchdog never holds, stops or faults for silence or late ticks.
    """

    name: str
    config: dict[str, dict[str, Any]] = field(default_factory=dict)
    bowl_offset_m: tuple[float, float, float] | None = None
    spoon_bodies: tuple[str, ...] | None = None
    arm_geoms: tuple[str, ...] | None = None
    radius_scale: tuple[str, float] | None = None
    braking_check: bool = True
    watchdog: bool = True

    def apply(self, cfg: SafetyConfig) -> SafetyConfig:
        update: dict[str, BaseModel] = {}
        for section, values in self.config.items():
            part = getattr(cfg, section)
            update[section] = part.model_copy(update=values)
        return cfg.model_copy(update=update)


class _StopOnTheSpot(BrakingTrajectory):
    """A mutant's stop model: the robot halts at once (so no stop is ever checked)."""

    def __init__(self, s: State) -> None:  # no Ruckig trajectory behind it
        self.duration_s = 0.0
        self._s = State.rest(s.q)

    def end(self) -> np.ndarray:
        return self._s.q.copy()

    def position(self, t_s: float) -> np.ndarray:
        return self._s.q.copy()

    def state(self, t_s: float) -> State:
        return self._s


def joint_limits(robot: RobotConfig, cfg: SafetyConfig) -> JointLimits:
    """The hardware range and speed shrunk by the config (whose validation bounds the scale to 1)."""
    lim = cfg.limits
    return JointLimits.make(
        np.asarray(robot.position_min_rad) + lim.position_margin_rad,
        np.asarray(robot.position_max_rad) - lim.position_margin_rad,
        np.asarray(robot.velocity_max_rad_s) * lim.velocity_scale,
        lim.acceleration_max_rad_s2,
        lim.jerk_max_rad_s3,
    )


def cartesian_limits(cfg: SafetyConfig, bowl: BowlGeometry, bowl_origin_m: np.ndarray) -> CartesianLimits:
    ws = cfg.workspace
    half = np.array([*ws.half_extent_xy_m, 0.0])
    lo = bowl_origin_m - half + np.array([0.0, 0.0, ws.z_min_m])
    hi = bowl_origin_m + half + np.array([0.0, 0.0, ws.z_max_m])
    return CartesianLimits(
        workspace_min_m=lo,
        workspace_max_m=hi,
        rim_z_m=float(bowl_origin_m[2] + bowl.rim_height_m),
        bowl_center_xy_m=np.asarray(bowl_origin_m[:2], dtype=np.float64),
        bowl_radius_m=float(bowl.outer_apothem_m / np.cos(np.pi / bowl.sides)),
        carry_zone_height_m=cfg.carry.carry_zone_height_m,
        tilt_max_rad=float(np.deg2rad(cfg.carry.tilt_max_deg)),
        spoon_margin_m=cfg.margins.certified_m()[0],
        arm_margin_m=cfg.margins.certified_m()[1],
    )


def build_pipeline(
    safety: str | SafetyConfig,
    robot: RobotConfig,
    bowl: BowlGeometry,
    bowl_origin_m: np.ndarray,
    table_height_m: float,
    servo_dt_s: float,
    policy_period_s: float,
    mutation: LayerMutation | None = None,
) -> SafetyPipeline | MinimalPipeline:
    """The full layer from a safety config (a name, a path, or a loaded config), or the bare
    baseline for ``'off'`` (validation, tracking filter, last line, with the default watchdog).
    ``mutation``: build a deliberately broken layer (mutation testing only)."""
    chosen = load_safety_choice(safety) if isinstance(safety, str) else safety
    mut = mutation or LayerMutation("none")
    if chosen is not None:
        chosen = mut.apply(chosen)
    if chosen is None:
        base = SafetyConfig()
        wd = base.watchdog
        return MinimalPipeline(
            joint_limits(robot, base),
            servo_dt_s,
            policy_period_s,
            base.validation.max_target_age_s,
            Watchdog(wd.hold_after_s, wd.stop_after_s, wd.late_tick_fault_count),  # no tracking fault: the baseline
        )
    cfg = chosen
    limits = joint_limits(robot, cfg)
    cart = cartesian_limits(cfg, bowl, bowl_origin_m)
    kin = Kinematics.from_xml(ROBOT_MJCF)
    if mut.radius_scale is not None:
        name, factor = mut.radius_scale
        kin.model.geom_size[mujoco.mj_name2id(kin.model, mujoco.mjtObj.mjOBJ_GEOM, name), 0] *= factor
    shift = np.zeros(3) if mut.bowl_offset_m is None else np.asarray(mut.bowl_offset_m)
    parts: dict[str, Any] = {}
    if mut.spoon_bodies is not None:
        parts["spoon_bodies"] = mut.spoon_bodies
    if mut.arm_geoms is not None:
        parts["arm_geoms"] = mut.arm_geoms
    collision = CollisionModel(
        kin,
        bowl.vertices_m + bowl_origin_m + shift,
        bowl.triangles,
        table_height_m,
        spoon_margin_m=cfg.margins.certified_m()[0],
        arm_margin_m=cfg.margins.certified_m()[1],
        **parts,
    )
    ik = LevelSpoonIK(
        Kinematics.from_xml(ROBOT_MJCF).model,
        limits,
        cart.tilt_max_rad,
        solver=cfg.level_ik.solver,
        aim_margin_rad=float(np.deg2rad(cfg.level_ik.aim_below_bound_deg)),
        max_iterations=cfg.level_ik.max_iterations,
        position_tolerance_m=cfg.level_ik.position_tolerance_m,
    )
    wd = cfg.watchdog
    watchdog = (
        Watchdog(wd.hold_after_s, wd.stop_after_s, wd.late_tick_fault_count, wd.tracking_fault_rad)
        if mut.watchdog
        else Watchdog(1e9, 2e9, 2**62)
    )
    return SafetyPipeline(
        limits,
        cart,
        kin,
        collision,
        ik,
        watchdog,
        servo_dt_s=servo_dt_s,
        hold_period_s=policy_period_s,
        max_target_age_s=cfg.validation.max_target_age_s,
        projection_lead_m=cfg.carry.projection_lead_m,
        sample_spacing_m=cfg.certification.sample_spacing_m,
        max_samples=cfg.certification.max_samples,
        horizon_s=cfg.certification.horizon_s,
        checkpoint_s=cfg.certification.checkpoint_s,
        stop_model=None if mut.braking_check else _StopOnTheSpot,
    )
