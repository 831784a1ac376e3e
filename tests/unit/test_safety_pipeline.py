"""The full safety layer (safety/pipeline.py SafetyPipeline) on the real robot model, bowl mesh and
table, built as the controller builds it (imrl_ctrl.safety_layer.build_pipeline), driven at 500 Hz
with 10 Hz targets."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import numpy as np
import pytest

from imrl_ctrl import config
from imrl_ctrl.safety_layer import build_pipeline
from imrl_ctrl.sim.bowls import make_bowl
from safety.pipeline import Mode, Outcome, PipelineOutput, SafetyPipeline, Verdict

DT = 0.002
PERIOD = 0.1
EVERY = 50  # servo ticks per policy target (10 Hz)
BOWL_ORIGIN = np.array([0.15, -0.30, 0.0])
LIMIT_TOL = 1e-6  # relative, as the last-line check

HOME = np.array([0.744, -1.209, 1.689, 1.541, 0.904, -0.664])  # spoon 10 cm above the rim, level
ENTRY_ABOVE = np.array([1.519, -0.866, 0.689, 1.724, 1.487, 0.271])
IN_BOWL = np.array([1.519, -0.851, 1.089, 1.31, 1.487, 0.271])  # tip below the rim: loaded
LIFT = np.array([0.967, -1.136, 1.606, 1.293, 0.987, -0.34])
CARRY = np.array([0.799, -1.165, 1.723, 1.462, 0.838, -0.625])  # 16 cm up, 8 deg tilt
CARRY_TILTED = CARRY + np.array([0.0, 0.0, 0.0, 0.6, 0.0, 0.0])  # 38 deg tilt
BELOW_TABLE = np.array([1.043, -0.797, 1.715, 0.77, 1.059, -0.237])
OUTSIDE_WORKSPACE = HOME + np.array([-1.6, 0.0, 0.0, 0.0, 0.0, 0.0])


@cache
def _scene() -> tuple[config.RobotConfig, object]:
    return config.load_robot(), make_bowl(config.load_bowl("white_circular"))


def _pipeline(q0: np.ndarray = HOME) -> SafetyPipeline:
    robot, bowl = _scene()
    pipe = build_pipeline("default", robot, bowl, BOWL_ORIGIN, 0.0, DT, PERIOD)
    assert isinstance(pipe, SafetyPipeline)
    v = pipe.reset(q0, 0.0)
    assert v.ok, v
    return pipe


@dataclass
class Run:
    """What a driven run produced, one entry per servo tick."""

    ticks: list[int] = field(default_factory=list)
    outs: list[PipelineOutput] = field(default_factory=list)
    submitted: list[tuple[int, Verdict]] = field(default_factory=list)
    loaded: list[bool] = field(default_factory=list)
    modes: list[Mode] = field(default_factory=list)

    def verdicts(self, stage: str) -> list[tuple[int, Verdict]]:
        """Verdicts of a stage (the plan's on a new target, then the servo tick's), with their tick."""
        planned = {k: v for k, v in self.submitted}
        out = []
        for k, o in zip(self.ticks, self.outs, strict=True):
            if k in planned and planned[k].stage == stage:
                out.append((k, planned[k]))
            out.extend((k, v) for v in o.verdicts if v.stage == stage)
        return out

    def array(self, name: str) -> np.ndarray:
        return np.array([getattr(o, name) for o in self.outs])


def _drive(
    pipe: SafetyPipeline,
    target: Callable[[int], object | None] | np.ndarray | None,
    k0: int,
    n: int,
    run: Run | None = None,
    each: Callable[[int, PipelineOutput], None] | None = None,
) -> Run:
    """Ticks k0 .. k0+n-1 at now = k*DT: a target every EVERY ticks (t_obs = now) when ``target``
    gives one, then one step."""
    run = Run() if run is None else run
    for k in range(k0, k0 + n):
        now = k * DT
        if k % EVERY == 0 and target is not None:
            q = target(k) if callable(target) else target
            if q is not None:
                run.submitted.append((k, pipe.submit(q, now, now)))
        out = pipe.step(now)
        run.ticks.append(k)
        run.outs.append(out)
        run.loaded.append(pipe.loaded)
        run.modes.append(pipe.mode)
        if each is not None:
            each(k, out)
    return run


def _assert_within_limits(pipe: SafetyPipeline, run: Run, prev_ddq: np.ndarray | None = None) -> None:
    """Every output within the position, velocity, acceleration limits and the jerk between
    consecutive outputs within the jerk limit (all relative LIMIT_TOL), and no output stops."""
    lim = pipe.limits
    q, dq, ddq = run.array("q"), run.array("dq"), run.array("ddq")
    assert not any(o.stop for o in run.outs)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq))
    assert np.all(q >= lim.position_min) and np.all(q <= lim.position_max)
    assert np.all(np.abs(dq) <= lim.velocity_max * (1 + LIMIT_TOL)), np.max(np.abs(dq) / lim.velocity_max)
    assert np.all(np.abs(ddq) <= lim.acceleration_max * (1 + LIMIT_TOL)), np.max(np.abs(ddq) / lim.acceleration_max)
    all_ddq = ddq if prev_ddq is None else np.vstack([prev_ddq, ddq])
    jerk = np.abs(np.diff(all_ddq, axis=0)) / DT
    assert np.all(jerk <= lim.jerk_max * (1 + LIMIT_TOL)), np.max(jerk / lim.jerk_max)
    # the positions move no faster than the velocity limit allows
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= lim.velocity_max * DT * (1 + LIMIT_TOL))


def _tip_tilt(pipe: SafetyPipeline, q: np.ndarray) -> tuple[np.ndarray, float]:
    pipe.kin.forward(q)
    return pipe.kin.tip_position(), pipe.kin.tilt_rad()


# --- reset ---------------------------------------------------------------------------------------


def test_reset_at_home_is_ok_and_holds() -> None:
    """reset at HOME is ok, empty, holding; steps hold HOME exactly at rest."""
    pipe = _pipeline()
    assert pipe.mode is Mode.HOLD and not pipe.loaded
    run = _drive(pipe, None, 0, 20)
    assert np.all(run.array("q") == HOME) and not np.any(run.array("dq")) and not np.any(run.array("ddq"))
    assert not any(o.stop or o.verdicts for o in run.outs)


def test_reset_in_the_bowl_counts_as_loaded() -> None:
    """A start with the tip below the rim over the bowl is ok and counts as loaded."""
    pipe = _pipeline(IN_BOWL)
    assert pipe.loaded


def test_reset_below_the_table_is_refused_with_the_reason() -> None:
    """reset at a configuration with the spoon below the table returns a not-ok certify verdict
    that says the start is unsafe and why (the table)."""
    robot, bowl = _scene()
    pipe = build_pipeline("default", robot, bowl, BOWL_ORIGIN, 0.0, DT, PERIOD)
    v = pipe.reset(BELOW_TABLE, 0.0)
    assert not v.ok and v.stage == "certify"
    assert "start configuration is not safe" in v.reason and "table" in v.reason


# --- a scoop ------------------------------------------------------------------------------------


def test_scoop_stream_runs_within_limits_and_loads_the_spoon() -> None:
    """HOME -> ENTRY_ABOVE -> IN_BOWL -> LIFT -> CARRY (1.5 s each, 10 Hz targets) runs without a stop,
    every output within the joint limits (pos, vel, acc, jerk), every submit accepted; the spoon is
    empty until it dips and loaded from then on; it ends at CARRY at rest."""
    pipe = _pipeline()
    seq = [ENTRY_ABOVE, IN_BOWL, LIFT, CARRY]
    run = _drive(pipe, lambda k: seq[min(k // 750, 3)], 0, 3300)
    _assert_within_limits(pipe, run, np.zeros((1, 6)))
    # CARRY is within the tilt bound: nothing is projected, nothing refused
    assert all(v.ok and v.stage == "validate" for _, v in run.submitted), [v for _, v in run.submitted if not v.ok]
    loaded = np.array(run.loaded)
    assert not loaded[:750].any()
    first = int(np.argmax(loaded))
    assert 750 <= first < 1500 and loaded[first:].all()
    tip, _ = _tip_tilt(pipe, run.outs[first].q)
    assert tip[2] < pipe.cart.rim_z_m and pipe.cart.over_bowl(tip)
    np.testing.assert_allclose(run.outs[-1].q, CARRY, atol=1e-6)
    np.testing.assert_allclose(run.outs[-1].dq, 0.0, atol=1e-9)
    # any brake on the way was the certification's (not a timing failure or the watchdog)
    assert {v.stage for _, o in zip(run.ticks, run.outs, strict=True) for v in o.verdicts} <= {"certify"}


def test_new_segment_clears_loaded() -> None:
    """new_segment() empties the spoon; above the rim it stays empty on the next steps."""
    pipe = _pipeline(IN_BOWL)
    assert pipe.loaded
    run = _drive(pipe, LIFT, 0, 600)
    assert all(run.loaded) and np.allclose(run.outs[-1].q, LIFT, atol=1e-6)
    pipe.new_segment()
    assert not pipe.loaded
    run = _drive(pipe, LIFT, 600, 10)
    assert not any(run.loaded)


# --- validation ---------------------------------------------------------------------------------


BAD_TARGETS = {
    "nan": lambda now: (np.where(np.arange(6) == 2, np.nan, HOME), now, "finite"),
    "inf": lambda now: (np.where(np.arange(6) == 4, -np.inf, HOME), now, "finite"),
    "shape": lambda now: (HOME[:5], now, "shape"),
    "stale": lambda now: (HOME, now - 0.5, "old"),
    "limits": lambda now: (HOME + np.array([0, 0, 0, 0, 0, 7.0]), now, "position limits"),
}


@pytest.mark.parametrize("kind", list(BAD_TARGETS))
def test_invalid_targets_are_dropped_and_the_robot_keeps_holding(kind: str) -> None:
    """A NaN, inf, wrong-shape, stale or out-of-range target is rejected by 'validate' (counted)
    and the robot keeps holding the last safe goal, at rest."""
    pipe = _pipeline()
    goal = HOME + np.array([0.05, 0.0, 0.03, 0.0, 0.0, 0.0])
    _drive(pipe, goal, 0, 401)  # the last valid target at tick 400: the watchdog holds from tick 551
    before = pipe.timing.state
    np.testing.assert_allclose(before.q, goal, atol=1e-9)
    verdicts = []
    outs = []
    for k in range(401, 550):  # within the watchdog's grace time; a bad target every 25 ticks
        now = k * DT
        if k % 25 == 10:
            q, t_obs, _ = BAD_TARGETS[kind](now)
            verdicts.append(pipe.submit(q, t_obs, now))
        outs.append(pipe.step(now))
    word = BAD_TARGETS[kind](0.0)[2]
    assert len(verdicts) == 6
    assert all(v.stage == "validate" and not v.ok and word in v.reason for v in verdicts)
    assert pipe.interventions["validate"] == 6
    for o in outs:
        np.testing.assert_allclose(o.q, goal, atol=1e-9)
        assert not np.any(o.dq) and not np.any(o.ddq) and not o.stop and not o.verdicts


# --- certification ------------------------------------------------------------------------------


def _brake_at_the_boundary(pipe: SafetyPipeline, target: np.ndarray, check: Callable | None = None) -> tuple[Run, int]:
    """The policy asks for an unsafe target until the layer brakes, goes quiet until the robot rests,
    then insists for 1 s. Returns the run and the next tick."""
    run = Run()
    k = 0
    while not run.verdicts("certify"):
        _drive(pipe, target, k, 1, run, check)
        k += 1
        assert k < 3000, "never braked"
    v = run.verdicts("certify")[0][1]
    assert "braking to a stop" in v.reason and v.outcome is Outcome.MODIFIED
    # the certified part of the segment ends within the horizon, then the robot brakes
    n_brake = 0
    while pipe.mode is not Mode.BRAKE:
        _drive(pipe, None, k, 1, run, check)
        k, n_brake = k + 1, n_brake + 1
        assert n_brake <= pipe.horizon_ticks, "no brake within the segment's horizon"
    n_quiet = int(np.ceil(pipe.limits.worst_braking_time_s() / DT)) + 2
    _drive(pipe, None, k, n_quiet, run, check)
    k += n_quiet
    assert pipe.mode is Mode.HOLD and run.outs[-1].dq.tolist() == [0.0] * 6, "not at rest after the worst stop"
    _drive(pipe, target, k, 500, run, check)
    return run, k + 500


@pytest.mark.parametrize("bad", ["below_table", "outside_workspace"])
def test_unsafe_target_brakes_to_rest_keeping_the_margins(bad: str) -> None:
    """Toward a target below the table or outside the workspace the pipeline brakes (a 'certify'
    verdict) and comes to rest within the worst braking time; every committed configuration keeps
    its clearance margins, the tip stays in the workspace and every output is within the limits;
    while the policy insists (each target resumes, each is braked again) it stays so."""
    pipe = _pipeline()
    target = BELOW_TABLE if bad == "below_table" else OUTSIDE_WORKSPACE
    cart = pipe.cart
    worst = {"spoon": np.inf, "arm": np.inf, "ws": -np.inf}

    def check(k: int, out: PipelineOutput) -> None:
        c = pipe.collision.clearances(out.q)
        worst["spoon"] = min(
            worst["spoon"], c.spoon_bowl_m - cart.spoon_margin_m, c.spoon_table_m - cart.spoon_margin_m
        )
        worst["arm"] = min(worst["arm"], c.arm_bowl_m - cart.arm_margin_m, c.arm_table_m - cart.arm_margin_m)
        tip, _ = _tip_tilt(pipe, out.q)
        worst["ws"] = max(worst["ws"], cart.workspace_excess_m(tip))

    run, _ = _brake_at_the_boundary(pipe, target, check)
    assert len(run.verdicts("certify")) >= 2
    # the target itself is valid: only certification shortens it (to its certified stop) or refuses it
    assert all(v.ok or v.stage == "certify" for _, v in run.submitted)
    _assert_within_limits(pipe, run, np.zeros((1, 6)))
    assert worst["spoon"] >= -1e-9 and worst["arm"] >= -1e-9, worst
    assert worst["ws"] <= 1e-9, worst
    # it got close to the boundary (the test exercises the margin), and never to the target
    assert worst["spoon"] < 0.002 or worst["ws"] > -0.002, worst
    assert np.max(np.abs(run.outs[-1].q - target)) > 0.05


@pytest.mark.parametrize("bad", ["below_table", "outside_workspace"])
def test_safe_target_resumes_after_a_certify_brake(bad: str) -> None:
    """After a certify brake at the boundary, a safe target (HOME) resumes tracking and gets there
    within the limits. Found: at the workspace boundary the first resumes are braked again (4 certify
    verdicts, ~0.3 s) before the robot gets out of the certification's resolution band."""
    pipe = _pipeline()
    run, k = _brake_at_the_boundary(pipe, BELOW_TABLE if bad == "below_table" else OUTSIDE_WORKSPACE)
    resumed = _drive(pipe, HOME, k, 2000)
    assert resumed.submitted and all(v.ok or v.stage == "certify" for _, v in resumed.submitted)
    first = resumed.ticks.index(resumed.submitted[0][0])
    assert resumed.modes[first] is Mode.TRACK and resumed.modes[first - 1] is Mode.HOLD
    _assert_within_limits(pipe, resumed, run.outs[-1].ddq[None, :])
    np.testing.assert_allclose(resumed.outs[-1].q, HOME, atol=1e-6)
    np.testing.assert_allclose(resumed.outs[-1].dq, 0.0, atol=1e-9)
    assert len(resumed.verdicts("certify")) <= 20  # a few resumes are braked again near the margin


# --- the carry rule -----------------------------------------------------------------------------


def _dip_then(pipe: SafetyPipeline, final: np.ndarray, n_final: int) -> Run:
    """Dip into the bowl, lift to CARRY, then turn gradually (over 1 s, like a policy would) to
    ``final``: each 10 Hz target is a small step, so the path between two levelled targets stays
    near level (a one-shot jump to a far tilted target can bulge past the bound on the way, and
    the layer then parks the robot at the bound: safe, but the test would not show levelling)."""
    seq = [ENTRY_ABOVE, IN_BOWL, LIFT, CARRY]
    run = _drive(pipe, lambda k: seq[min(k // 750, 3)], 0, 3000)
    assert pipe.loaded
    return _drive(pipe, lambda k: CARRY + min((k - 3000) / 500, 1.0) * (final - CARRY), 3000, n_final, run)


def test_loaded_spoon_is_levelled_in_the_carry_zone() -> None:
    """After dipping, a tilted carry target (38 deg) is projected by 'level_ik' (ok False, the tilt in
    the reason) and every committed setpoint of the loaded spoon in the carry zone is within the tilt
    bound; the levelled target is reached near CARRY_TILTED's tip."""
    pipe = _pipeline()
    bound = pipe.cart.tilt_max_rad
    run = _dip_then(pipe, CARRY_TILTED, 1000)
    proj = [v for k, v in run.submitted if k >= 3000 and v.stage == "level_ik"]
    assert len(proj) >= 5 and all(not v.ok and "projected" in v.reason for v in proj)
    assert max(v.magnitude for v in proj) > 0.1  # joint 3 is turned back by a good part of its 0.6 rad
    in_zone = 0
    for o, loaded in zip(run.outs, run.loaded, strict=True):
        tip, tilt = _tip_tilt(pipe, o.q)
        if pipe.in_carry_zone(tip, loaded):
            in_zone += 1
            assert tilt <= bound + 1e-4, np.rad2deg(tilt)
    assert in_zone > 500
    _assert_within_limits(pipe, run, np.zeros((1, 6)))
    end_tip, end_tilt = _tip_tilt(pipe, run.outs[-1].q)
    want_tip, _ = _tip_tilt(pipe, CARRY_TILTED)
    assert end_tilt <= bound + 1e-4
    assert np.linalg.norm(end_tip - want_tip) < 0.01
    assert pipe.interventions["level_ik"] == len(proj)


def test_empty_spoon_is_not_levelled() -> None:
    """An empty spoon (never dipped) given CARRY_TILTED is not projected: it gets there tilted."""
    pipe = _pipeline()
    run = _drive(pipe, CARRY_TILTED, 0, 1000)
    assert not any(run.loaded)
    assert all(v.ok and v.stage == "validate" for _, v in run.submitted)
    np.testing.assert_allclose(run.outs[-1].q, CARRY_TILTED, atol=1e-6)
    _, tilt = _tip_tilt(pipe, run.outs[-1].q)
    assert tilt > pipe.cart.tilt_max_rad + np.deg2rad(10.0)
    assert pipe.interventions["level_ik"] == 0


# --- the silence watchdog -----------------------------------------------------------------------


def test_silent_policy_brakes_to_rest_then_stops() -> None:
    """One far target, then silence: the committed segment ends in its certified stop (moving fast at
    the end of the horizon, at rest within the worst braking time after it), past hold_after_s a
    'watchdog' verdict says so; past stop_after_s the output says stop, at the held pose."""
    pipe = _pipeline()
    wd = pipe.watchdog
    run = _drive(pipe, lambda k: ENTRY_ABOVE if k == 0 else None, 0, 560)
    hits = run.verdicts("watchdog")
    k_hold, v_hold = hits[0]
    assert k_hold * DT > wd.hold_after_s and (k_hold - 1) * DT <= wd.hold_after_s + 1e-9
    assert not v_hold.ok and "silent" in v_hold.reason
    k_end = pipe.horizon_ticks - 1  # the last tracked row
    assert run.modes[k_end] is Mode.TRACK and run.modes[k_end + 1] is Mode.BRAKE
    assert np.max(np.abs(run.outs[k_end].dq)) > 0.3  # it was moving when the segment ended
    held = [k for k, m in zip(run.ticks, run.modes, strict=True) if m is Mode.HOLD and k > k_end]
    assert held and held[0] * DT <= k_end * DT + pipe.limits.worst_braking_time_s() + DT
    stops = [k for k, o in zip(run.ticks, run.outs, strict=True) if o.stop]
    assert stops and stops[0] * DT > wd.stop_after_s and (stops[0] - 1) * DT <= wd.stop_after_s + 1e-9
    _assert_within_limits(pipe, Run(run.ticks[: stops[0]], run.outs[: stops[0]]), np.zeros((1, 6)))
    rest = run.outs[stops[0] - 1]
    assert not np.any(rest.dq)
    for o in run.outs[stops[0] :]:
        assert o.stop and np.array_equal(o.q, rest.q) and o.verdicts[0].stage == "watchdog"
    assert wd.counters["silence_holds"] == 1
    assert pipe.interventions["watchdog"] >= 2  # the brake, then each stop
    # the robot never got to the target
    assert np.max(np.abs(rest.q - ENTRY_ABOVE)) > 0.1
