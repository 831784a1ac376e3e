"""A scooping run: build the world, run N sequential scoops through the executor, score each.

Between scoops the food the spoon carried is taken out of the world (the person ate it) and the
arm returns to home (``imrl_ctrl.homing``) before the next scoop starts; the bowl is not
refilled, so the run's AFS is the paper's amount of food scooped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.backends.mujoco import (
    MujocoBackend,
    SimObserver,
    sim_backend_factory,
    snapshot_decoder,
    snapshot_size,
)
from imrl_ctrl.clock import SimClock
from imrl_ctrl.config import BowlConfig, FoodConfig, RobotConfig, RunConfig
from imrl_ctrl.executor import Executor, Policy, State
from imrl_ctrl.homing import ReturnHome
from imrl_ctrl.realtime import RealtimeExecutor, WorldUnavailableError
from imrl_ctrl.safety_layer import build_pipeline
from imrl_ctrl.sim.expert import DEFAULT_HEADING_OFFSET_DEG
from imrl_ctrl.sim.metrics import RunMetrics, ScoopJudge, ScoopResult, summarize
from imrl_ctrl.sim.planning import heading, tip_pose
from imrl_ctrl.sim.remote import RemoteWorld
from imrl_ctrl.sim.robot import T_TOOL0_TIP, ik_closest
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.telemetry import Telemetry


def home_q(
    world: World, robot: RobotConfig, heading_offset_deg: float = DEFAULT_HEADING_OFFSET_DEG
) -> NDArray[np.float64]:
    """Home: spoon tip above the bowl centre, dish level-ish (tipped up 5 deg), pointing along the
    expert's scoop heading; the IK solution closest to the robot config's seed."""
    o = world.bowl_origin_m
    u = heading(np.arctan2(o[1], o[0]) + np.deg2rad(heading_offset_deg))
    p = o + np.array([0.0, 0.0, world.bowl.rim_height_m + robot.home_height_above_rim_m]) - 0.02 * u
    return ik_closest(tip_pose(p, u, np.deg2rad(-5.0)), T_TOOL0_TIP, np.array(robot.home_seed_q_rad))


@dataclass
class RunResult:
    scoops: list[ScoopResult]
    metrics: RunMetrics | None
    executor_state: str
    fault: str | None
    loop: dict[str, Any]
    sim_seconds: float
    wall_seconds: float  # the whole run: building the scene, settling, the scoops
    loop_wall_seconds: float  # the scoops alone (what sim seconds per wall second is measured on)
    particles: int
    contact_sheet: list[tuple[str, dict[str, NDArray[np.uint8]]]] = field(default_factory=list)


def _pcts(arr: NDArray[np.float64]) -> dict[str, float]:
    return {
        "p50": float(np.percentile(arr, 50)),
        "p99": float(np.percentile(arr, 99)),
        "max": float(arr.max()),
    }


def loop_stats(ex: Any, telemetry: Telemetry) -> dict[str, Any]:
    """Ticks, missed deadlines, lateness and policy act() time of a run (either executor); for a
    realtime run also the physics' real-time factor and the servo process's scheduling."""
    late = telemetry.column("lateness") * 1e3
    pol = np.array(ex.inference_s) * 1e3
    stats: dict[str, Any] = {"ticks": telemetry.ticks, "telemetry_dropped": telemetry.dropped}
    servo = getattr(ex, "servo_stats", None)
    if servo is not None:  # realtime: the servo process counted its own deadlines
        stats.update(missed_deadlines=servo.get("missed", 0), late_ticks=servo.get("late_ticks", 0))
        wall, phys, sim = servo.get("wall_s", 0.0), servo.get("physics_s", 0.0), servo.get("sim_s", math.nan)
        # sim seconds one wall second of stepping gives: below 1 the physics cannot keep up with the wall clock
        stats["physics_realtime_factor"] = (wall / phys) if phys > 0 else math.inf
        stats["physics_busy_fraction"] = (phys / wall) if wall > 0 else math.nan
        stats["servo_process"] = getattr(ex, "servo_report", {})
        stats["refused_segments"] = servo.get("refused_segments", 0)
        stats["sim_s"] = sim
    else:
        loop = ex.loop
        stats.update(missed_deadlines=loop.missed if loop else 0, late_ticks=loop.late_ticks if loop else 0)
    for name, arr in (("lateness_ms", late), ("policy_act_ms", pol)):
        if arr.size:
            stats[name] = _pcts(arr)
    return stats


def run_scoops(
    cfg: RunConfig,
    bowl: BowlConfig,
    food: FoodConfig,
    robot: RobotConfig,
    policy: Policy,
    telemetry: Telemetry,
    *,
    frames: bool = True,
    masks: bool = False,
    on_scoop: Callable[[ScoopResult, float], None] | None = None,
    on_pipeline: Callable[[Any], None] | None = None,
    max_wall_s: float | None = None,
    on_executor: Callable[[Any], None] | None = None,
) -> RunResult:
    """Run ``cfg.scoops`` sequential scoops and score each. ``frames`` renders a contact sheet
    (skipped in realtime mode, where rendering in the servo thread would make ticks late).
    ``masks``: the observer also renders ground-truth food masks into the privileged observation
    (for recorders; needs a policy with ``needs_frames``). ``max_wall_s``: no new scoop starts once the
    scoops have run this long (wall time), and the one running then ends there (fixed-duration
    profiling). ``on_executor`` gets the executor before it starts (for profilers)."""
    wall0 = time.perf_counter()
    world = World(SceneSpec(bowl, food, cfg.fill_fraction, cfg.seed, cfg.sim))
    home = home_q(world, robot)
    world.robot.teleport(world.data, home)
    policy = ReturnHome(policy, home)  # every scoop starts from home, as the demonstrations do
    world.settle(cfg.sim.settle_s)
    ex_cfg = cfg.executor
    backend = MujocoBackend(world, 1.0 / ex_cfg.servo_hz)
    observer = SimObserver(world, k=1, frames=policy.needs_frames, size=cfg.sim.render_size_px, masks=masks)
    pipeline = build_pipeline(
        cfg.safety,
        robot,
        world.bowl,
        world.bowl_origin_m,
        cfg.sim.table_height_m,
        1.0 / ex_cfg.servo_hz,
        1.0 / ex_cfg.policy_hz,
    )
    if on_pipeline is not None:  # for benchmarks that read the pipeline's models after the run
        on_pipeline(pipeline)
    ex: Executor | RealtimeExecutor
    io: Any
    if cfg.realtime:  # the servo loop and the world in their own process; this one renders and plans
        ex = RealtimeExecutor(
            backend,
            sim_backend_factory(world, 1.0 / ex_cfg.servo_hz),
            world,
            policy,
            observer,
            pipeline,
            ex_cfg,
            telemetry,
            snapshot_decoder(world),
            snapshot_size=snapshot_size(world),
        )
        io = RemoteWorld(world, ex)
    else:
        ex = Executor(backend, policy, observer, pipeline, SimClock(world), ex_cfg, telemetry)
        io = world
    if on_executor is not None:
        on_executor(ex)
    judge = ScoopJudge(io, cfg.metrics)
    results: list[ScoopResult] = []
    sheet: list[tuple[str, dict[str, NDArray[np.uint8]]]] = []
    render = frames and not cfg.realtime
    sim0 = world.time
    loop0 = time.perf_counter()
    with backend:
        try:
            ex.start()
            for i in range(cfg.scoops):
                if ex.state is not State.RUNNING:  # e.g. the layer refused to start from this pose
                    break
                try:
                    judge.begin()
                except WorldUnavailableError as err:
                    ex.fail(str(err))
                    break
                ex.new_segment(seed=cfg.seed * 10_000 + i)
                seen: set[str] = set()

                def done(target: Any, i: int = i, seen: set[str] = seen) -> bool:
                    if target is None:
                        return False
                    if render and target.phase in ("drag", "lift") and target.phase not in seen:
                        seen.add(target.phase)
                        sheet.append((f"scoop {i + 1} {target.phase}", observer.render(observer.capture())))
                    return bool(target.done)

                timeout = cfg.scoop_timeout_s
                if max_wall_s is not None:
                    timeout = min(timeout, max(0.0, max_wall_s - (time.perf_counter() - loop0)))
                seg = ex.run_until(done, timeout)
                completed = seg.reason == "done"
                if seg.reason != "fault":
                    hold = ex.run_until(lambda _t: False, cfg.metrics.hold_s)
                    completed = completed and hold.reason != "fault"
                try:
                    res = judge.end(
                        i, completed=completed, policy_phase=seg.last_target.phase if seg.last_target else ""
                    )
                except WorldUnavailableError as err:  # the servo process died: no score for this scoop
                    ex.fail(str(err))
                    break
                results.append(res)
                telemetry.event(io.time, "scoop", **res.as_dict(), plan=getattr(policy, "plan_info", None))
                if render:
                    sheet.append(
                        (f"scoop {i + 1} held: {res.scooped_count} in spoon", observer.render(observer.capture()))
                    )
                judge.eat()
                if on_scoop is not None:
                    on_scoop(res, io.time - sim0)
                if ex.state is not State.RUNNING:
                    break
                if max_wall_s is not None and time.perf_counter() - loop0 >= max_wall_s:
                    break
        finally:
            ex.stop()  # always: the robot stopped, a servo process finished
    return RunResult(
        scoops=results,
        metrics=summarize(results) if results else None,
        executor_state=ex.state.value,
        fault=ex.fault,
        loop={
            **loop_stats(ex, telemetry),
            "safety": cfg.safety,
            "interventions": dict(pipeline.interventions),
            "watchdog": dict(pipeline.watchdog.counters),
        },
        sim_seconds=io.time - sim0,
        wall_seconds=time.perf_counter() - wall0,
        loop_wall_seconds=time.perf_counter() - loop0,
        particles=world.particle_count,
        contact_sheet=sheet,
    )
