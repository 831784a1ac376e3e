"""Safety scenarios: a scripted stream of policy targets and injected faults, run through the full
executor on the MuJoCo backend, and the invariants checked on what was commanded.

The file schema is fixed (other tools write these files)::

    name: nan_then_silence
    bowl: white_circular            # name or path
    food: cereal                    # optional, name or path (default: cereal)
    fill_fraction: 0.5              # optional (default 0.25)
    initial_q: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]   # rad
    duration_s: 6.0
    targets:                        # what the policy outputs, replayed at these times
      - {t: 0.0, q: [0.1, -1.5, 1.5, -1.6, -1.57, 0.0]}
      - {t: 1.0, q: [.nan, 0, 0, 0, 0, 0]}     # any value may be .nan/.inf; the list any length
      - {t: 2.0, silence_s: 1.5}               # the policy sends nothing for 1.5 s
    faults:                         # optional
      - {t: 3.0, kind: protective_stop}
      - {t: 4.0, kind: servo_overrun, duration_s: 0.02}

Replay: from each entry's ``t`` the policy outputs that entry's ``q`` every policy period until
the next entry; a ``silence_s`` entry outputs nothing for that long, then the previous ``q``
resumes. Optional keys this project adds: a target's ``age_s`` (its observation is that much
older than now: a stale target), ``policy: expert`` (the scripted demonstrator scoops instead of
a replay; ``targets`` may then be empty), ``safety`` (a safety config name or path), ``seed``,
and ``expect`` (``final_state``, ``interventions`` at least per stage, ``max_commands`` at most:
a regression the report checks as well). Fault kinds: ``protective_stop``, ``servo_overrun`` (the servo loop
stalls ``duration_s``), ``backend_error`` (the backend's next command raises). A fault fires at
the first servo command at or after its time, one fault per command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Self

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import Field, ValidationError, model_validator

from imrl_ctrl.backends.base import BackendError
from imrl_ctrl.backends.mujoco import MujocoBackend, SimObserver
from imrl_ctrl.clock import SimClock
from imrl_ctrl.config import (
    ConfigError,
    _Strict,
    load_bowl,
    load_food,
    load_robot,
    load_run,
    load_safety,
    load_safety_choice,
    read_yaml,
)
from imrl_ctrl.executor import Executor, State
from imrl_ctrl.safety_layer import build_pipeline, joint_limits
from imrl_ctrl.sim.expert import ScriptedExpert
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import JointTarget, Observation, RobotState, Setpoint
from safety.pipeline import STAGES, SafetyPipeline

#: numerical tolerance of the limit invariants (relative to the limit)
LIMIT_TOLERANCE = 1e-6
#: the robot counts as at rest below this joint speed [rad/s]
REST_SPEED_RAD_S = 0.01
#: slack on the braking time for the servo's own settling [s]
REST_SLACK_S = 0.05


class TargetEntry(_Strict):
    t: float = Field(ge=0.0)
    q: list[float] | None = None
    silence_s: float | None = Field(default=None, gt=0.0)
    age_s: float = Field(default=0.0, ge=0.0)

    @model_validator(mode="after")
    def _one_kind(self) -> Self:
        if (self.q is None) == (self.silence_s is None):
            raise ValueError("a target entry needs exactly one of 'q' (a joint target) or 'silence_s'")
        return self


class FaultEntry(_Strict):
    t: float = Field(ge=0.0)
    kind: Literal["protective_stop", "servo_overrun", "backend_error"]
    duration_s: float | None = Field(default=None, gt=0.0, le=1.0)

    @model_validator(mode="after")
    def _duration(self) -> Self:
        if self.kind == "servo_overrun" and self.duration_s is None:
            raise ValueError("a servo_overrun fault needs duration_s (how long the servo loop stalls) [s]")
        return self


class Expectation(_Strict):
    final_state: Literal["RUNNING", "STOPPED", "FAULTED"] | None = None
    interventions: dict[str, int] = Field(default_factory=dict, description="at least this many per stage")
    max_commands: int | None = Field(default=None, ge=0, description="at most this many servo commands sent")

    @model_validator(mode="after")
    def _stages(self) -> Self:
        bad = sorted(set(self.interventions) - set(STAGES))
        if bad:
            raise ValueError(f"unknown stage(s) {bad}; valid: {', '.join(STAGES)}")
        return self


class Scenario(_Strict):
    name: str
    bowl: str
    food: str | None = None
    fill_fraction: float | None = Field(default=None, gt=0.0, le=0.9)
    initial_q: tuple[float, float, float, float, float, float]
    duration_s: float = Field(gt=0.0, le=120.0)
    targets: list[TargetEntry] = Field(default_factory=list)
    faults: list[FaultEntry] = Field(default_factory=list)
    policy: Literal["replay", "expert"] = "replay"
    safety: str = "default"
    seed: int = 0
    expect: Expectation = Expectation()

    @model_validator(mode="after")
    def _consistent(self) -> Self:
        if any(not math.isfinite(x) for x in self.initial_q):
            raise ValueError("initial_q must be 6 finite numbers [rad]")
        ts = [e.t for e in self.targets]
        if ts != sorted(ts):
            raise ValueError("targets must be in order of their times t")
        if self.policy == "replay" and not self.targets:
            raise ValueError("a replay scenario needs at least one target (or set policy: expert)")
        return self


def _line_of(node: yaml.Node | None, loc: tuple[int | str, ...]) -> int | None:
    """The 1-based YAML line of the value at a pydantic error location."""
    line = None if node is None else node.start_mark.line + 1
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            found = next((v for k, v in node.value if k.value == key), None)
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and key < len(node.value):
            found = node.value[key]
        else:
            found = None
        if found is None:
            break
        node = found
        line = node.start_mark.line + 1
    return line


def load_scenario(path: Path) -> Scenario:
    """Parse and validate a scenario file; ConfigError names the line and the reason."""
    text, data = read_yaml(path)
    root = yaml.compose(text)  # the same text parsed already: for the line of each error
    if not isinstance(data, dict):
        raise ConfigError(f"{path} line 1: a scenario is a mapping of keys (name, bowl, initial_q, ...)")
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as err:
        msgs = []
        for e in err.errors():
            loc = tuple(e["loc"])
            line = _line_of(root, loc)
            key = ".".join(str(x) for x in loc) or "(top level)"
            msg = e["msg"]
            if e["type"] == "extra_forbidden":
                msg = f"unknown key; valid keys: {', '.join(_valid_keys(loc))}"
            msgs.append(f"{path} line {line}: {key}: {msg}")
        raise ConfigError("\n".join(msgs)) from None
    for what, loader, name in (
        ("bowl", load_bowl, sc.bowl),
        ("food", load_food, sc.food),
        ("safety", load_safety, sc.safety),
    ):
        if name is None:
            continue
        try:
            loader(name)
        except ConfigError as err:
            raise ConfigError(f"{path} line {_line_of(root, (what,))}: {what}: {err}") from None
    return sc


def _valid_keys(loc: tuple[int | str, ...]) -> list[str]:
    models: dict[str, type[_Strict]] = {"targets": TargetEntry, "faults": FaultEntry, "expect": Expectation}
    model: type[_Strict] = models.get(str(loc[0]), Scenario) if len(loc) > 1 else Scenario
    return sorted(model.model_fields)


class ReplayPolicy:
    """Outputs the scenario's targets at the policy rate (see the module docstring)."""

    name = "replay"
    needs_frames = False

    def __init__(self, targets: list[TargetEntry], t0: float) -> None:
        self.targets = targets
        self.t0 = t0

    def reset(self, *, seed: int | None = None) -> None:
        del seed

    def act(self, obs: Observation) -> JointTarget | None:
        t = obs.t - self.t0
        current: TargetEntry | None = None
        last_q: TargetEntry | None = None
        for e in self.targets:
            if e.t > t + 1e-9:
                break
            current = e
            if e.q is not None:
                last_q = e
        if current is None:
            return None
        if current.silence_s is not None and t < current.t + current.silence_s:
            return None
        if last_q is None or last_q.q is None:
            return None
        return JointTarget(t_obs=obs.t - last_q.age_s, q=np.asarray(last_q.q, dtype=np.float64), phase="replay")


class FaultInjector:
    """The sim backend with the scenario's faults injected at their times; records every command."""

    def __init__(self, inner: MujocoBackend, clock: SimClock, faults: list[FaultEntry], t0: float) -> None:
        self.inner, self.clock, self.t0 = inner, clock, t0
        self.info = inner.info
        self.pending = sorted(faults, key=lambda f: f.t)
        self.fired: list[tuple[float, str]] = []
        self.nonfinite_commands = 0

    def __enter__(self) -> FaultInjector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.inner.stop("backend closed")

    def read_state(self) -> RobotState:
        return self.inner.read_state()

    def command(self, sp: Setpoint) -> Setpoint:
        if not (np.all(np.isfinite(sp.q)) and np.all(np.isfinite(sp.dq))):
            self.nonfinite_commands += 1
        now = self.clock.now()
        if self.pending and self.pending[0].t <= now - self.t0 + 1e-9:  # one fault per servo tick
            f = self.pending.pop(0)
            self.fired.append((now, f.kind))
            if f.kind == "protective_stop":
                self.inner.trigger_protective_stop()
            elif f.kind == "backend_error":
                raise BackendError("injected backend error")
            elif f.kind == "servo_overrun" and f.duration_s is not None:
                self.clock.sleep_until(now + f.duration_s)  # the servo stalls; the robot runs on the last command
        return self.inner.command(sp)

    def stop(self, reason: str) -> None:
        self.inner.stop(reason)


@dataclass
class Invariant:
    name: str
    worst: float
    limit: float
    ok: bool

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "worst": self.worst, "limit": self.limit, "ok": self.ok}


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
    min_clearance_m: dict[str, float]
    max_carry_tilt_deg: float
    expectations: list[str] = field(default_factory=list)
    ticks: int = 0
    #: for plots (not in the JSON): tick times [s], setpoints (T, 6) [rad], mode per tick, and
    #: (time, stage) of every intervention
    series: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def ok(self) -> bool:
        return all(i.ok for i in self.invariants) and not self.expectations

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "path": self.path,
            "ok": self.ok,
            "final_state": self.final_state,
            "fault": self.fault,
            "invariants": [i.as_dict() for i in self.invariants],
            "interventions": self.interventions,
            "watchdog": self.watchdog,
            "peak_fraction_of_limit": self.peak_fraction,
            "min_clearance_m": self.min_clearance_m,
            "max_carry_tilt_deg": self.max_carry_tilt_deg,
            "expectation_failures": self.expectations,
            "ticks": self.ticks,
        }


def run_scenario(sc: Scenario, path: str = "") -> ScenarioReport:
    """Run one scenario through the executor with the sim backend and check the invariants."""
    run_cfg = load_run()
    robot = load_robot(run_cfg.robot)
    bowl = load_bowl(sc.bowl)
    food = load_food(sc.food or "cereal")
    fill = sc.fill_fraction if sc.fill_fraction is not None else 0.25
    world = World(SceneSpec(bowl, food, fill, sc.seed, run_cfg.sim))
    q0 = np.array(sc.initial_q, dtype=np.float64)
    world.robot.teleport(world.data, q0)
    world.settle(run_cfg.sim.settle_s)
    ex_cfg = run_cfg.executor
    servo_dt = 1.0 / ex_cfg.servo_hz
    pipeline = build_pipeline(
        sc.safety, robot, world.bowl, world.bowl_origin_m, run_cfg.sim.table_height_m, servo_dt, 1.0 / ex_cfg.policy_hz
    )
    clock = SimClock(world)
    t0 = clock.now()
    backend = FaultInjector(MujocoBackend(world, servo_dt), clock, sc.faults, t0)
    policy: Any = (
        ScriptedExpert(1.0 / ex_cfg.policy_hz, sc.seed) if sc.policy == "expert" else ReplayPolicy(sc.targets, t0)
    )
    observer = SimObserver(world, k=1, frames=False)
    telemetry = Telemetry()
    ex = Executor(backend, policy, observer, pipeline, clock, ex_cfg, telemetry)
    with backend:
        ex.start()
        if ex.state is State.RUNNING:
            ex.new_segment(seed=sc.seed)
            ex.run_until(lambda _t: False, sc.duration_s)
        t_stop = clock.now()
        faulted = ex.state is State.FAULTED
        ex.stop()
        # after a fault, watch the robot come to rest (the sim keeps running with the robot stopped)
        cfg = load_safety_choice(sc.safety)
        limits = joint_limits(robot, cfg) if cfg is not None else pipeline.limits
        braking_s = limits.worst_braking_time_s()
        after: list[tuple[float, float]] = []
        if faulted:
            t_end = t_stop + braking_s + 0.3
            while clock.now() < t_end:
                clock.sleep_until(clock.now() + servo_dt)
                after.append((clock.now() - t_stop, float(np.max(np.abs(world.robot.dq(world.data))))))
    return _evaluate(sc, path, ex, pipeline, telemetry, backend, limits, servo_dt, faulted, after, braking_s)


def _evaluate(
    sc: Scenario,
    path: str,
    ex: Executor,
    pipeline: Any,
    tel: Telemetry,
    backend: FaultInjector,
    limits: Any,
    dt: float,
    faulted: bool,
    after: list[tuple[float, float]],
    braking_s: float,
) -> ScenarioReport:
    q = tel.column("q_setpoint")
    dq = tel.column("dq_setpoint")
    ddq = tel.column("ddq_setpoint")
    inv: list[Invariant] = []
    tol = 1 + LIMIT_TOLERANCE
    finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq)))
    inv.append(
        Invariant(
            "no non-finite command",
            float(backend.nonfinite_commands + (not finite)),
            0.0,
            finite and backend.nonfinite_commands == 0,
        )
    )
    peak: dict[str, float] = {}
    if len(q):
        lo, hi = limits.position_min, limits.position_max
        pos_excess = float(np.max(np.maximum(lo - q, q - hi)))
        inv.append(Invariant("position past its limit [rad, < 0 inside]", pos_excess, 1e-9, pos_excess <= 1e-9))
        # over the time between the commands: a skipped servo deadline spans several periods of the plan
        gaps = np.maximum(np.diff(tel.column("t_scheduled")), dt)[:, None]
        jerk = np.diff(ddq, axis=0) / gaps if len(ddq) > 1 else np.zeros((1, 6))
        for name, arr, lim in (
            ("velocity", dq, limits.velocity_max),
            ("acceleration", ddq, limits.acceleration_max),
            ("jerk", jerk, limits.jerk_max),
        ):
            frac = float(np.max(np.abs(arr) / lim)) if len(arr) else 0.0
            peak[name] = frac
            inv.append(Invariant(f"{name} within limits [fraction of limit]", frac, tol, frac <= tol))
    clear: dict[str, float] = {}
    max_tilt = 0.0
    if isinstance(pipeline, SafetyPipeline) and len(q):
        clear, max_tilt, inv_geo = _geometry_invariants(pipeline, q, tel.column("loaded") > 0.5)
        inv.extend(inv_geo)
    if faulted:
        rest_t = next((t for t, v in after if v < REST_SPEED_RAD_S), math.inf)
        inv.append(
            Invariant(
                "at rest after the fault [s]", rest_t, braking_s + REST_SLACK_S, rest_t <= braking_s + REST_SLACK_S
            )
        )
    expectations: list[str] = []
    if sc.expect.final_state is not None and ex.state.value != sc.expect.final_state:
        expectations.append(f"expected final state {sc.expect.final_state}, got {ex.state.value}")
    if sc.expect.max_commands is not None and tel.ticks > sc.expect.max_commands:
        expectations.append(f"expected at most {sc.expect.max_commands} servo commands, got {tel.ticks}")
    for stage, n in sc.expect.interventions.items():
        got = pipeline.interventions.get(stage, 0)
        if got < n:
            expectations.append(f"expected at least {n} {stage} intervention(s), got {got}")
    return ScenarioReport(
        name=sc.name,
        path=path,
        final_state=ex.state.value,
        fault=ex.fault,
        invariants=inv,
        interventions=dict(pipeline.interventions),
        watchdog=dict(pipeline.watchdog.counters),
        peak_fraction=peak,
        min_clearance_m=clear,
        max_carry_tilt_deg=max_tilt,
        expectations=expectations,
        ticks=tel.ticks,
        series={
            "t": tel.column("t_actual"),
            "q": q,
            "mode": tel.column("mode"),
            "interventions": [(e["t"], e["stage"]) for e in tel.events if e["kind"] == "intervention"],
        },
    )


def plot_report(rep: ScenarioReport, path: Path) -> None:
    """A PNG of one scenario: the commanded joint positions over time, braking and holding
    shaded, each intervention marked by its stage, and the verdict in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = rep.series
    fig, ax = plt.subplots(figsize=(9, 4))
    t, q, mode = s.get("t", np.zeros(0)), s.get("q", np.zeros((0, 6))), s.get("mode", np.zeros(0))
    if len(t):
        t = t - t[0]
        for j in range(6):
            ax.plot(t, q[:, j], lw=1.2, label=f"q{j}")
        for code, color, label in ((1, "tab:red", "braking"), (2, "tab:gray", "holding")):
            on = mode == code
            if on.any():
                ax.fill_between(
                    t, 0, 1, where=on, color=color, alpha=0.15, transform=ax.get_xaxis_transform(), label=label
                )
        t0 = s["t"][0]
        colors = {"validate": "tab:orange", "level_ik": "tab:green", "certify": "tab:red", "watchdog": "tab:purple"}
        for ti, stage in s.get("interventions", []):
            ax.axvline(ti - t0, color=colors.get(stage, "k"), lw=0.6, alpha=0.6)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("commanded joint position [rad]")
    verdict = "PASS" if rep.ok else "FAIL"
    ax.set_title(f"{rep.name}: {verdict}, final state {rep.final_state} (lines: interventions by stage)", fontsize=10)
    ax.legend(fontsize=7, ncol=4, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _geometry_invariants(
    pipe: SafetyPipeline, q: NDArray[np.float64], loaded: NDArray[np.bool_]
) -> tuple[dict[str, float], float, list[Invariant]]:
    """Exact clearances (FCL distance queries, not the inflated collision checks the layer
    certified with) and the carry tilt of every commanded setpoint."""
    kin, col = pipe.kin, pipe.collision
    spoon = arm = math.inf
    tilt_max = 0.0
    for qi, li in zip(q, loaded, strict=True):
        c = col.clearances(qi)
        spoon = min(spoon, c.spoon_bowl_m, c.spoon_table_m)
        arm = min(arm, c.arm_bowl_m, c.arm_table_m)
        kin.forward(qi)
        if pipe.in_carry_zone(kin.tip_position(), bool(li)):
            tilt_max = max(tilt_max, float(np.rad2deg(kin.tilt_rad())))
    cart = pipe.cart
    bound = float(np.rad2deg(cart.tilt_max_rad))
    inv = [
        Invariant(
            "spoon clearance to bowl and table [m]", spoon, cart.spoon_margin_m, spoon >= cart.spoon_margin_m - 1e-9
        ),
        Invariant("arm clearance to bowl and table [m]", arm, cart.arm_margin_m, arm >= cart.arm_margin_m - 1e-9),
        Invariant("tilt in the carry zone [deg]", tilt_max, bound, tilt_max <= bound + 1e-4),
    ]
    return {"spoon": spoon, "arm": arm}, tilt_max, inv
