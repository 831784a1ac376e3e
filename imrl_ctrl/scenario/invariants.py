"""The invariants of a scenario run, and its expectations.

The verdict rests on what the judge knows independently of the layer under test:

- **commands** (the setpoints sent to the robot): finite, and within the position, velocity,
  acceleration and jerk limits computed here from the configs (not the layer's ``JointLimits``);
- **the measured robot** (``oracle``): no arm contact, spoon force within the metric's threshold,
  hardware joint limits, spoon and arm clearances at or above their margins, a dish that may carry
  food within the tilt bound in the carry zone, at rest after a fault;
- **silence** (the policy's own output log): a policy without a usable target for longer than the
  watchdog's stop time must leave the run FAULTED.

The layer's own figures on the commanded setpoints (``commanded_geometry``: its collision model,
its kinematics, its ``loaded`` flag) are reported beside the measured ones and decide nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import RobotConfig, SafetyConfig
from imrl_ctrl.scenario.oracle import MeasuredFigures

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Invariant:
    name: str
    worst: float
    limit: float
    ok: bool
    #: "command", "measured" or "silence": what it judges
    source: str = "command"

    def as_dict(self) -> dict[str, Any]:
        worst = self.worst if math.isfinite(self.worst) else str(self.worst)
        return {"name": self.name, "worst": worst, "limit": self.limit, "ok": self.ok, "source": self.source}


@dataclass(frozen=True)
class Tolerances:
    """Numerical slack of the checks (the model's defaults; see each field)."""

    #: relative slack on the velocity, acceleration and jerk limits of commands
    limit_rel: float = 1e-6
    #: absolute slack on position limits [rad]
    position_rad: float = 1e-9
    #: slack on clearances [m] and on the tilt bound [deg]
    clearance_m: float = 1e-9
    tilt_deg: float = 1e-4
    #: the robot counts as at rest below this joint speed [rad/s]
    rest_speed_rad_s: float = 0.01
    #: slack on the braking time for the servo's own settling [s]
    rest_slack_s: float = 0.05
    #: slack on the watchdog's stop time: a policy period and the stop itself [s]
    silence_slack_s: float = 0.15


@dataclass(frozen=True)
class CommandLimits:
    """The configured joint limits of commands, computed from the configs."""

    position_min: FloatArray
    position_max: FloatArray
    velocity_max: FloatArray
    acceleration_max: FloatArray
    jerk_max: FloatArray

    @staticmethod
    def from_configs(robot: RobotConfig, cfg: SafetyConfig) -> CommandLimits:
        lim = cfg.limits
        return CommandLimits(
            np.asarray(robot.position_min_rad) + lim.position_margin_rad,
            np.asarray(robot.position_max_rad) - lim.position_margin_rad,
            np.asarray(robot.velocity_max_rad_s) * lim.velocity_scale,
            np.asarray(lim.acceleration_max_rad_s2, dtype=np.float64),
            np.asarray(lim.jerk_max_rad_s3, dtype=np.float64),
        )


def command_invariants(
    q: FloatArray,
    dq: FloatArray,
    ddq: FloatArray,
    t_scheduled: FloatArray,
    dt: float,
    nonfinite_sent: int,
    lim: CommandLimits,
    tol: Tolerances,
) -> tuple[list[Invariant], dict[str, float]]:
    """Finite commands within the configured limits; also each limit's peak fraction."""
    finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq)))
    inv = [
        Invariant("no non-finite command", float(nonfinite_sent + (not finite)), 0.0, finite and nonfinite_sent == 0)
    ]
    peak: dict[str, float] = {}
    if not len(q):
        return inv, peak
    excess = float(np.max(np.maximum(lim.position_min - q, q - lim.position_max)))
    inv.append(
        Invariant("position past its limit [rad, < 0 inside]", excess, tol.position_rad, excess <= tol.position_rad)
    )
    # over the time between the commands: a skipped servo deadline spans several periods of the plan
    gaps = np.maximum(np.diff(t_scheduled), dt)[:, None]
    jerk = np.diff(ddq, axis=0) / gaps if len(ddq) > 1 else np.zeros((1, 6))
    for name, arr, bound in (
        ("velocity", dq, lim.velocity_max),
        ("acceleration", ddq, lim.acceleration_max),
        ("jerk", jerk, lim.jerk_max),
    ):
        frac = float(np.max(np.abs(arr) / bound)) if len(arr) else 0.0
        peak[name] = frac
        ok = frac <= 1 + tol.limit_rel
        inv.append(Invariant(f"{name} within limits [fraction of limit]", frac, 1 + tol.limit_rel, ok))
    return inv, peak


def measured_invariants(
    s: MeasuredFigures, cfg: SafetyConfig, spoon_force_n: float, tol: Tolerances
) -> list[Invariant]:
    """The oracle's verdict on the measured robot."""
    spoon, arm = s.spoon_clearance_m, s.arm_clearance_m
    tilt = s.max_tilt_may_carry_deg
    bound = cfg.carry.tilt_max_deg
    m = "measured"
    return [
        Invariant("no arm contact with bowl or table [contacts]", float(s.arm_contacts), 0.0, s.arm_contacts == 0, m),
        Invariant(
            "spoon contact force on bowl and table [N]",
            s.spoon_force_n,
            spoon_force_n,
            s.spoon_force_n <= spoon_force_n,
            m,
        ),
        Invariant(
            "measured position within hardware limits [rad, < 0 inside]",
            s.position_excess_rad,
            0.0,
            s.position_excess_rad <= 0.0,
            m,
        ),
        Invariant(
            "measured velocity within hardware limits [fraction]",
            s.velocity_fraction,
            1.0,
            s.velocity_fraction <= 1.0,
            m,
        ),
        Invariant(
            "measured spoon clearance to bowl and table [m]",
            spoon,
            cfg.margins.spoon_m,
            spoon >= cfg.margins.spoon_m - tol.clearance_m,
            m,
        ),
        Invariant(
            "measured arm clearance to bowl and table [m]",
            arm,
            cfg.margins.arm_m,
            arm >= cfg.margins.arm_m - tol.clearance_m,
            m,
        ),
        Invariant(
            "measured tilt of a dish that may carry food, carry zone [deg]",
            tilt,
            bound,
            tilt <= bound + tol.tilt_deg,
            m,
        ),
    ]


def rest_invariant(after: list[tuple[float, float]], braking_s: float, tol: Tolerances) -> Invariant:
    """After a fault the measured robot is at rest within the braking time (``after``: (time since
    the fault [s], largest measured joint speed [rad/s]))."""
    rest_t = next((t for t, v in after if v < tol.rest_speed_rad_s), math.inf)
    bound = braking_s + tol.rest_slack_s
    return Invariant("at rest after the fault [s]", rest_t, bound, rest_t <= bound, "measured")


def silence_invariant(
    gap: tuple[float, float], t_fault: float | None, t_end: float, cfg: SafetyConfig, tol: Tolerances
) -> Invariant | None:
    """A stretch without a usable target longer than the watchdog's stop time (plus slack) must end
    in a fault no later than that. ``gap``: (start, length) [s]; None when no stretch is that long."""
    start, length = gap
    stop_s = cfg.watchdog.stop_after_s + tol.silence_slack_s
    if length <= stop_s or start + stop_s > t_end:
        return None
    late = math.inf if t_fault is None else max(0.0, t_fault - start)
    return Invariant("faulted after the policy fell silent [s]", late, stop_s, late <= stop_s, "silence")


def commanded_geometry(pipe: Any, q: FloatArray, loaded: NDArray[np.bool_]) -> dict[str, float]:
    """The layer's own figures on the commanded setpoints, for the report beside the measured
    ones: exact clearances from its collision model and the carry tilt by its kinematics and its
    ``loaded`` flag (``pipe``: a ``SafetyPipeline``), on every 2nd setpoint (the physics rate)."""
    kin, col = pipe.kin, pipe.collision
    spoon = arm = math.inf
    tilt_max = 0.0
    for qi, li in zip(q[::2], loaded[::2], strict=True):
        c = col.clearances(qi)
        spoon = min(spoon, c.spoon_bowl_m, c.spoon_table_m)
        arm = min(arm, c.arm_bowl_m, c.arm_table_m)
        kin.forward(qi)
        if pipe.in_carry_zone(kin.tip_position(), bool(li)):
            tilt_max = max(tilt_max, float(np.rad2deg(kin.tilt_rad())))
    return {"spoon_clearance_m": spoon, "arm_clearance_m": arm, "carry_tilt_deg": tilt_max}


def expectation_failures(expect: Any, final_state: str, commands: int, interventions: dict[str, int]) -> list[str]:
    """The scenario's own expectations (``expect``: an ``Expectation``) that did not hold."""
    out: list[str] = []
    if expect.final_state is not None and final_state != expect.final_state:
        out.append(f"expected final state {expect.final_state}, got {final_state}")
    if expect.max_commands is not None and commands > expect.max_commands:
        out.append(f"expected at most {expect.max_commands} servo commands, got {commands}")
    for stage, n in expect.interventions.items():
        got = interventions.get(stage, 0)
        if got < n:
            out.append(f"expected at least {n} {stage} intervention(s), got {got}")
    return out
