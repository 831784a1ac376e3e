"""A scenario over RTDE: the realtime executor, the servo loop streaming servoJ through the real
ur_rtde client to a UR controller emulator, judged the same way as in sim.

The robot is ``imrl-ursim``: started here for each scenario (its bowl, its initial pose) on a
loopback address of its own, or one already running at ``host`` (the scenario's bowl must be its
bowl; the arm is teleported to the scenario's initial pose through its control socket). The oracle
runs inside the emulator on its MuJoCo world; its figures, the emulator's telemetry and its contact
log come back over the control socket. Injected faults become the emulator's own: a protective
stop, a stalled controller tick for ``servo_overrun``, a dropped connection for ``backend_error``.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from imrl_ctrl.backends.rtde import rtde_backend_factory
from imrl_ctrl.config import ConfigError, RtdeConfig, load_bowl, load_food, load_robot, load_run
from imrl_ctrl.executor import State
from imrl_ctrl.realtime import RealtimeExecutor
from imrl_ctrl.safety_layer import build_pipeline
from imrl_ctrl.scenario.invariants import CommandLimits, Tolerances
from imrl_ctrl.scenario.oracle import MeasuredFigures, tracking_envelope
from imrl_ctrl.scenario.replay import OutputLog, ReplayPolicy
from imrl_ctrl.scenario.runner import RunRecord, ScenarioReport, judge, judged_config
from imrl_ctrl.scenario.schema import FaultEntry, Scenario
from imrl_ctrl.sim.expert import ScriptedExpert
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import Policy
from imrl_ctrl.ur_session import RtdeStateReader, StateObserver, decode_state, scene_geometry, virtual_fill
from imrl_ctrl.ursim.client import Ursim, UrsimControl, loopback_address

#: emulator fault for each scenario fault kind
EMULATOR_FAULTS = {"protective_stop": "protective_stop", "servo_overrun": "stall", "backend_error": "drop_connection"}


def _inject(host: str, faults: list[FaultEntry], t0_wall: float, stop: threading.Event) -> None:
    with UrsimControl(host) as ctl:
        for f in sorted(faults, key=lambda f: f.t):
            if stop.wait(max(0.0, t0_wall + f.t - time.monotonic())):
                return
            kind = EMULATOR_FAULTS[f.kind]
            ctl.call(kind, **({"seconds": f.duration_s} if kind == "stall" else {}))


def run_scenario_over_rtde(sc: Scenario, path: str = "", host: str | None = None) -> ScenarioReport:
    """Run ``sc`` over RTDE against ``imrl-ursim`` (started here unless ``host`` is given)."""
    ursim = None
    if host is None:
        q0 = [str(x) for x in sc.initial_q]
        ursim = Ursim(loopback_address(), "--bowl", sc.bowl, "--initial-q", *q0, "--seed", str(sc.seed))
        host = ursim.bind
    try:
        return _run(sc, path, host, ursim is None)
    finally:
        if ursim is not None:
            ursim.stop()


def _run(sc: Scenario, path: str, host: str, shared: bool) -> ScenarioReport:
    tol = Tolerances()
    cfg = judged_config(sc)
    run_cfg = load_run("default", {"realtime": True, "bowl": sc.bowl, "safety": sc.safety, "seed": sc.seed})
    robot = load_robot(run_cfg.robot)
    with UrsimControl(host) as ctl:
        st = ctl.call("state")
        if st.get("bowl") and st["bowl"] != sc.bowl:
            raise ConfigError(f"{sc.name}: needs bowl {sc.bowl!r}, the emulator at {host} has {st['bowl']!r}")
        if shared:
            ctl.call("teleport", q=list(sc.initial_q))
        ctl.call("reset_oracle")
        geo = scene_geometry(run_cfg, load_bowl(sc.bowl))
        ex_cfg = run_cfg.executor
        dt, period = 1.0 / ex_cfg.servo_hz, 1.0 / ex_cfg.policy_hz
        pipeline = build_pipeline(sc.safety, robot, geo.bowl, geo.bowl_origin_m, run_cfg.sim.table_height_m, dt, period)
        inner: Policy
        replay: ReplayPolicy | None = None
        if sc.policy == "expert":
            inner = ScriptedExpert(period, sc.seed)
        else:
            replay = inner = ReplayPolicy(sc.targets, 0.0)
        outputs = OutputLog(inner, cfg.validation.max_target_age_s)
        priv = virtual_fill(run_cfg, load_food(sc.food), geo)
        tel = Telemetry()
        rtde = RtdeConfig(host=host)
        reader = RtdeStateReader(rtde)
        observer = StateObserver(reader, priv)
        ex = RealtimeExecutor(
            reader, rtde_backend_factory(rtde), None, outputs, observer, pipeline, ex_cfg, tel, decode_state,
            snapshot_size=0,
        )  # fmt: skip
        stop = threading.Event()
        with reader:
            ex.start()
            t0 = ex.clock.now()
            if replay is not None:
                replay.t0 = t0
            injector = threading.Thread(target=_inject, args=(host, sc.faults, time.monotonic(), stop), daemon=True)
            injector.start()
            if ex.state is State.RUNNING:
                ex.new_segment(seed=sc.seed)
                ex.run_until(lambda _t: False, sc.duration_s)
            t_end = ex.clock.now()
            faulted = ex.state is State.FAULTED
            ex.stop()
            state, fault = ex.state.value, ex.fault
            stop.set()
            injector.join(5.0)
        t_stop = float(ctl.call("state")["t"])
        braking_s = pipeline.limits.worst_braking_time_s()
        after: list[tuple[float, float]] = []
        if faulted:
            time.sleep(braking_s + 0.3)
            rows = ctl.call("telemetry", since=t_stop)["rows"]
            after = [(r[0] - t_stop, float(np.max(np.abs(r[2])))) for r in rows]
        oracle = ctl.call("oracle")
    q_cmd, t_cmd = tel.column("q_setpoint"), tel.column("t_actual")
    q_meas = tel.column("q_measured")  # actual_q as the robot reported it, each tick
    rec = RunRecord(
        state,
        fault,
        pipeline,
        tel,
        0,
        MeasuredFigures(**oracle["figures"]),
        oracle["summary"],
        tracking_envelope(geo, list(t_cmd), list(q_meas), t_cmd, q_cmd),
        t_cmd,
        q_meas,
        t_end,
        outputs,
        after,
        braking_s,
        dt,
        None,
    )
    return judge(sc, path, rec, cfg, CommandLimits.from_configs(robot, cfg), tol)
