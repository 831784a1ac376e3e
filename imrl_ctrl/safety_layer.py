"""Builds the safety pipeline for a scene: the composition root of ``safety/`` (which imports
nothing of ``imrl_ctrl``). The bowl is handed on as the same generated mesh the sim uses."""

from __future__ import annotations

import numpy as np

from imrl_ctrl.config import RobotConfig, SafetyConfig, load_safety_choice
from imrl_ctrl.sim.bowls import BowlGeometry
from imrl_ctrl.sim.scene import ASSET_DIR
from safety.collision import CollisionModel
from safety.kinematics import Kinematics
from safety.level_ik import LevelSpoonIK
from safety.limits import CartesianLimits, JointLimits
from safety.pipeline import MinimalPipeline, SafetyPipeline
from safety.watchdog import Watchdog

ROBOT_MJCF = ASSET_DIR / "ur3e.xml"


def joint_limits(robot: RobotConfig, cfg: SafetyConfig) -> JointLimits:
    lim = cfg.limits
    return JointLimits.from_hardware(
        robot.position_min_rad,
        robot.position_max_rad,
        robot.velocity_max_rad_s,
        position_margin_rad=lim.position_margin_rad,
        velocity_scale=lim.velocity_scale,
        acceleration_max=lim.acceleration_max_rad_s2,
        jerk_max=lim.jerk_max_rad_s3,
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
        spoon_margin_m=cfg.margins.spoon_m,
        arm_margin_m=cfg.margins.arm_m,
    )


def build_pipeline(
    safety: str | SafetyConfig,
    robot: RobotConfig,
    bowl: BowlGeometry,
    bowl_origin_m: np.ndarray,
    table_height_m: float,
    servo_dt_s: float,
    policy_period_s: float,
) -> SafetyPipeline | MinimalPipeline:
    """The full layer from a safety config (a name, a path, or a loaded config), or the bare
    baseline for ``'off'`` (validation, tracking filter, last line, with the default watchdog)."""
    chosen = load_safety_choice(safety) if isinstance(safety, str) else safety
    if chosen is None:
        base = SafetyConfig()
        wd = base.watchdog
        return MinimalPipeline(
            joint_limits(robot, base),
            servo_dt_s,
            policy_period_s,
            base.validation.max_target_age_s,
            Watchdog(wd.hold_after_s, wd.stop_after_s, wd.late_tick_fault_count),
        )
    cfg = chosen
    limits = joint_limits(robot, cfg)
    cart = cartesian_limits(cfg, bowl, bowl_origin_m)
    kin = Kinematics.from_xml(ROBOT_MJCF)
    collision = CollisionModel(
        kin,
        bowl.vertices_m + bowl_origin_m,
        bowl.triangles,
        table_height_m,
        spoon_margin_m=cfg.margins.spoon_m,
        arm_margin_m=cfg.margins.arm_m,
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
    return SafetyPipeline(
        limits,
        cart,
        kin,
        collision,
        ik,
        Watchdog(wd.hold_after_s, wd.stop_after_s, wd.late_tick_fault_count),
        servo_dt_s=servo_dt_s,
        hold_period_s=policy_period_s,
        max_target_age_s=cfg.validation.max_target_age_s,
        projection_lead_m=cfg.carry.projection_lead_m,
        sample_spacing_m=cfg.certification.sample_spacing_m,
        max_samples=cfg.certification.max_samples,
        horizon_s=cfg.certification.horizon_s,
        checkpoint_s=cfg.certification.checkpoint_s,
    )
