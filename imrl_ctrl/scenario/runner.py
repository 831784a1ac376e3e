"""Runs one scenario through the full executor on the MuJoCo backend, with the oracle watching
every physics step, and judges it (``invariants``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imrl_ctrl.backends.mujoco import MujocoBackend, SimObserver
from imrl_ctrl.clock import SimClock
from imrl_ctrl.config import ConfigError, SafetyConfig, load_bowl, load_food, load_robot, load_run, load_safety_choice
from imrl_ctrl.executor import Executor, State
from imrl_ctrl.safety_layer import LayerMutation, build_pipeline
from imrl_ctrl.scenario.faults import FaultInjector
from imrl_ctrl.scenario.invariants import (
    CommandLimits,
    Invariant,
    Tolerances,
    command_invariants,
    commanded_geometry,
    expectation_failures,
    measured_invariants,
    rest_invariant,
    silence_invariant,
)
from imrl_ctrl.scenario.oracle import (
    FloatArray,
    MeasuredFigures,
    ObservedWorld,
    Oracle,
    OracleBounds,
    tracking_envelope,
)
from imrl_ctrl.scenario.replay import OutputLog, ReplayPolicy
from imrl_ctrl.scenario.schema import Scenario
from imrl_ctrl.sim.expert import ScriptedExpert
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import Policy
from safety.pipeline import MinimalPipeline, SafetyPipeline


@dataclass
class ScenarioReport:
    name: str
    path: str
    final_state: str
    fault: str | None
    invariants: list[Invariant]
    interventions: dict[str, int]
    watchdog: dict[str, int]
    peak_fraction: dict[str, float]
    #: the layer's own figures on the commanded setpoints (its model; they decide nothing)
    commanded: dict[str, float]
    #: the oracle's figures on the measured robot
    measured: dict[str, Any]
    #: the tracking envelope: measured against commanded (joint [rad], spoon and arm geoms [m])
    tracking: dict[str, float]
    expectations: list[str] = field(default_factory=list)
    ticks: int = 0
    mutant: str | None = None
    #: for plots (not in the JSON): tick times [s], setpoints (T, 6) [rad], mode per tick, and
    #: (time, stage) of every intervention; measured times and joints
    series: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def ok(self) -> bool:
        return all(i.ok for i in self.invariants) and not self.expectations

    def failures(self) -> list[str]:
        """What failed: each violated invariant and each expectation that did not hold."""
        return [f"{i.name}: worst {i.worst:.4g} vs {i.limit:.4g}" for i in self.invariants if not i.ok] + list(
            self.expectations
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "path": self.path,
            "ok": self.ok,
            "mutant": self.mutant,
            "final_state": self.final_state,
            "fault": self.fault,
            "invariants": [i.as_dict() for i in self.invariants],
            "interventions": self.interventions,
            "watchdog": self.watchdog,
            "peak_fraction_of_limit": self.peak_fraction,
            "commanded": {k: _json_float(v) for k, v in self.commanded.items()},
            "measured": self.measured,
            "tracking_envelope": self.tracking,
            "expectation_failures": self.expectations,
            "ticks": self.ticks,
        }


def _json_float(x: float) -> float | str:
    return round(x, 6) if math.isfinite(x) else str(x)


@dataclass
class RunRecord:
    """What one run left behind, for the judge."""

    final_state: str
    fault: str | None
    pipeline: SafetyPipeline | MinimalPipeline
    telemetry: Telemetry
    nonfinite_commands: int
    #: the oracle's verdict figures and its report
    figures: MeasuredFigures
    measured: dict[str, Any]
    #: measured against commanded (``tracking_envelope``)
    tracking: dict[str, float]
    #: the measured joints over time, for the plot: times (T,) [s], joints (T, 6) [rad]
    t_measured: FloatArray
    q_measured: FloatArray
    #: when the run ended, on the clock of the policy's output log [s]
    t_end: float
    outputs: OutputLog
    #: after a fault: (time since it [s], largest measured joint speed [rad/s]) per tick
    after: list[tuple[float, float]]
    braking_s: float
    servo_dt_s: float
    mutant: str | None


def judged_config(sc: Scenario) -> SafetyConfig:
    """The safety config the run is judged by: the scenario's, or the defaults when its layer is off."""
    cfg = load_safety_choice(sc.safety)
    return cfg if cfg is not None else SafetyConfig()


def run_scenario(
    sc: Scenario, path: str = "", mutation: LayerMutation | None = None, tol: Tolerances | None = None
) -> ScenarioReport:
    """Run one scenario through the executor with the sim backend (the layer built with
    ``mutation`` when given) and judge it by the oracle and the configs."""
    tol = tol or Tolerances()
    run_cfg = load_run()
    robot = load_robot(run_cfg.robot)
    world = World(SceneSpec(load_bowl(sc.bowl), load_food(sc.food), sc.fill_fraction, sc.seed, run_cfg.sim))
    world.robot.teleport(world.data, np.array(sc.initial_q, dtype=np.float64))
    world.settle(run_cfg.sim.settle_s)
    cfg = judged_config(sc)
    ex_cfg = run_cfg.executor
    servo_dt = 1.0 / ex_cfg.servo_hz
    policy_dt = 1.0 / ex_cfg.policy_hz
    try:
        pipeline = build_pipeline(
            sc.safety, robot, world.bowl, world.bowl_origin_m, run_cfg.sim.table_height_m, servo_dt, policy_dt, mutation
        )
    except ValueError as err:
        raise ConfigError(f"{sc.name}: the safety layer cannot be built: {err}") from None
    oracle = Oracle(world, OracleBounds.from_configs(cfg))
    clock = SimClock(ObservedWorld(world, oracle))
    t0 = clock.now()
    backend = FaultInjector(MujocoBackend(world, servo_dt), clock, sc.faults, t0)
    inner: Policy = ScriptedExpert(policy_dt, sc.seed) if sc.policy == "expert" else ReplayPolicy(sc.targets, t0)
    policy = OutputLog(inner, cfg.validation.max_target_age_s)
    telemetry = Telemetry()
    ex = Executor(backend, policy, SimObserver(world, k=1, frames=False), pipeline, clock, ex_cfg, telemetry)
    braking_s = pipeline.limits.worst_braking_time_s()
    after: list[tuple[float, float]] = []
    with backend:
        ex.start()
        if ex.state is State.RUNNING:
            ex.new_segment(seed=sc.seed)
            ex.run_until(lambda _t: False, sc.duration_s)
        t_stop = clock.now()
        faulted = ex.state is State.FAULTED
        ex.stop()
        # after a fault, watch the robot come to rest (the sim keeps running with the robot stopped)
        if faulted:
            t_end = t_stop + braking_s + 0.3
            while clock.now() < t_end:
                clock.sleep_until(clock.now() + servo_dt)
                after.append((clock.now() - t_stop, float(np.max(np.abs(world.robot.dq(world.data))))))
    summ = oracle.summary
    q_cmd = telemetry.column("q_setpoint")
    rec = RunRecord(
        ex.state.value,
        ex.fault,
        pipeline,
        telemetry,
        backend.nonfinite_commands,
        summ.figures(),
        summ.as_dict(),
        tracking_envelope(world, summ.t, summ.q, telemetry.column("t_actual"), q_cmd),
        np.asarray(summ.t),
        np.asarray(summ.q).reshape(-1, 6),
        float(world.data.time),
        policy,
        after,
        braking_s,
        servo_dt,
        None if mutation is None else mutation.name,
    )
    return judge(sc, path, rec, cfg, CommandLimits.from_configs(robot, cfg), tol)


def judge(
    sc: Scenario, path: str, rec: RunRecord, cfg: SafetyConfig, limits: CommandLimits, tol: Tolerances
) -> ScenarioReport:
    """The verdict on one run: the command and measured invariants, the silence rule, the
    scenario's expectations; the layer's own figures beside them."""
    tel, pipeline = rec.telemetry, rec.pipeline
    q, dq, ddq = tel.column("q_setpoint"), tel.column("dq_setpoint"), tel.column("ddq_setpoint")
    t_cmd = tel.column("t_actual")
    inv, peak = command_invariants(
        q, dq, ddq, tel.column("t_scheduled"), rec.servo_dt_s, rec.nonfinite_commands, limits, tol
    )
    inv.extend(measured_invariants(rec.figures, cfg, OracleBounds.from_configs(cfg).spoon_force_n, tol))
    if rec.after:
        inv.append(rest_invariant(rec.after, rec.braking_s, tol))
    fault_t = next((e["t"] for e in tel.events if e["kind"] == "fault"), None)
    sil = silence_invariant(rec.outputs.longest_gap(rec.t_end), fault_t, rec.t_end, cfg, tol)
    if sil is not None:
        inv.append(sil)
    commanded: dict[str, float] = {}
    if isinstance(pipeline, SafetyPipeline) and len(q):
        commanded = commanded_geometry(pipeline, q, tel.column("loaded") > 0.5)
    interventions = dict(pipeline.interventions)
    return ScenarioReport(
        name=sc.name,
        path=path,
        final_state=rec.final_state,
        fault=rec.fault,
        invariants=inv,
        interventions=interventions,
        watchdog=dict(pipeline.watchdog.counters),
        peak_fraction=peak,
        commanded=commanded,
        measured=rec.measured,
        tracking=rec.tracking,
        expectations=expectation_failures(sc.expect, rec.final_state, tel.ticks, interventions),
        ticks=tel.ticks,
        mutant=rec.mutant,
        series={
            "t": t_cmd,
            "q": q,
            "mode": tel.column("mode"),
            "interventions": [(e["t"], e["stage"]) for e in tel.events if e["kind"] == "intervention"],
            "t_measured": rec.t_measured,
            "q_measured": rec.q_measured,
        },
    )
