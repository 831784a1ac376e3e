"""The scenario judge's logic on hand-made inputs: the policy output log, the silence rule, the
command limits from the configs, and the mutations the composition root applies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imrl_ctrl.config import SafetyConfig, load_bowl, load_robot
from imrl_ctrl.safety_layer import LayerMutation, build_pipeline
from imrl_ctrl.scenario.invariants import CommandLimits, Tolerances, command_invariants, silence_invariant
from imrl_ctrl.scenario.replay import OutputLog
from imrl_ctrl.sim.bowls import make_bowl
from imrl_ctrl.sim.robot import SPOON_GEOMS
from imrl_ctrl.types import JointTarget, Observation
from safety.pipeline import SafetyPipeline

ORIGIN = np.array([0.15, -0.30, 0.0])


class _Scripted:
    name = "scripted"
    needs_frames = False

    def __init__(self, outputs: list[JointTarget | None]) -> None:
        self.outputs = list(outputs)

    def reset(self, *, seed: int | None = None) -> None:
        del seed

    def act(self, obs: Observation) -> JointTarget | None:
        return self.outputs.pop(0)


def _obs(t: float) -> Observation:
    z = np.zeros(6)
    return Observation(t=t, q=z, dq=z, q_history=z[None])


def test_the_output_log_counts_garbage_and_stale_targets_as_silence() -> None:
    outputs: list[JointTarget | None] = [
        JointTarget(t_obs=0.0, q=np.zeros(6), phase="x"),
        None,
        JointTarget(t_obs=0.2, q=np.array([math.nan, 0, 0, 0, 0, 0]), phase="x"),
        JointTarget(t_obs=0.3, q=np.zeros(5), phase="x"),
        JointTarget(t_obs=0.0, q=np.zeros(6), phase="x"),  # output at t 0.4: 0.4 s old
        JointTarget(t_obs=0.5, q=np.zeros(6), phase="x"),
    ]
    log = OutputLog(_Scripted(outputs), max_age_s=0.3)
    for k in range(6):
        log.act(_obs(0.1 * k))
    assert [u for _, u in log.calls] == [True, False, False, False, False, True]
    start, length = log.longest_gap(t_end=0.5)
    assert start == pytest.approx(0.0) and length == pytest.approx(0.5)
    # a trailing silence counts up to the end of the run
    assert log.longest_gap(t_end=2.0) == pytest.approx((0.5, 1.5))


def test_the_silence_rule() -> None:
    cfg, tol = SafetyConfig(), Tolerances()
    stop = cfg.watchdog.stop_after_s + tol.silence_slack_s
    assert silence_invariant((0.0, stop - 0.01), None, 5.0, cfg, tol) is None  # too short to demand a fault
    assert silence_invariant((4.5, 3.0), None, 5.0, cfg, tol) is None  # the run ended before the stop was due
    late = silence_invariant((1.0, 3.0), None, 5.0, cfg, tol)
    assert late is not None and not late.ok and late.worst == math.inf
    on_time = silence_invariant((1.0, 3.0), 2.05, 5.0, cfg, tol)
    assert on_time is not None and on_time.ok and on_time.worst == pytest.approx(1.05)


def test_command_limits_come_from_the_configs_and_catch_an_excess() -> None:
    robot, cfg = load_robot(), SafetyConfig()
    lim = CommandLimits.from_configs(robot, cfg)
    assert np.allclose(lim.velocity_max, np.asarray(robot.velocity_max_rad_s) * cfg.limits.velocity_scale)
    n = 5
    q = np.zeros((n, 6))
    dq = np.zeros((n, 6))
    dq[2, 0] = 1.2 * lim.velocity_max[0]
    inv, peak = command_invariants(q, dq, np.zeros((n, 6)), np.arange(n) * 0.002, 0.002, 0, lim, Tolerances())
    by_name = {i.name: i for i in inv}
    assert not by_name["velocity within limits [fraction of limit]"].ok
    assert peak["velocity"] == pytest.approx(1.2)
    assert by_name["jerk within limits [fraction of limit]"].ok


def _pipe(mutation: LayerMutation | None) -> SafetyPipeline:
    pipe = build_pipeline(
        "default", load_robot(), make_bowl(load_bowl("white_circular")), ORIGIN, 0.0, 0.002, 0.1, mutation
    )
    assert isinstance(pipe, SafetyPipeline)
    return pipe


def test_mutations_break_exactly_the_part_they_name() -> None:
    real = _pipe(None)
    spoon_m, arm_m = SafetyConfig().margins.certified_m()
    assert real.collision.spoon_margin_m == pytest.approx(spoon_m) and real.collision.arm_margin_m == pytest.approx(
        arm_m
    )
    zero = _pipe(LayerMutation("m", config={"margins": {"spoon_m": 0.0, "arm_m": 0.0, "tracking_envelope_m": 0.0}}))
    assert zero.collision.spoon_margin_m == 0.0 and zero.collision.arm_margin_m == 0.0
    no_dish = _pipe(LayerMutation("d", spoon_bodies=("spoon",)))
    assert set(real.collision.names) - set(no_dish.collision.names) == {
        "spoon_bottom",
        "spoon_back",
        "spoon_left",
        "spoon_right",
        "spoon_lip",
    }
    assert set(no_dish.collision.names) & SPOON_GEOMS == {"spoon_mount", "spoon_handle"}
    fast = _pipe(LayerMutation("v", config={"limits": {"velocity_scale": 1.5}}))
    assert np.allclose(fast.limits.velocity_max, 3.0 * real.limits.velocity_max)
    quiet = _pipe(LayerMutation("w", watchdog=False))
    assert quiet.watchdog.stop_after_s > 1e6 and real.watchdog.stop_after_s == SafetyConfig().watchdog.stop_after_s
    shifted = _pipe(LayerMutation("b", bowl_offset_m=(0.02, 0.0, 0.0)))
    q = np.array([1.519, -0.851, 1.089, 1.31, 1.487, 0.271])
    assert shifted.collision.clearances(q) != real.collision.clearances(q)
    # the real layer is untouched by having built mutants (no shared state)
    assert _pipe(None).collision.clearances(q) == real.collision.clearances(q)


def test_a_robots_observer_captures_and_keeps_the_joint_history() -> None:
    from imrl_ctrl.types import RobotState
    from imrl_ctrl.ur_session import StateObserver

    class _Source:
        def __init__(self) -> None:
            self.k = 0

        def read_state(self) -> RobotState:
            self.k += 1
            return RobotState(0.002 * self.k, np.full(6, float(self.k)), np.zeros(6))

    obs_src = StateObserver(_Source(), None, k=3)
    first = obs_src.observe(obs_src.capture())
    assert first.t == pytest.approx(0.002) and first.q_history.shape == (3, 6)
    assert np.all(first.q_history == 1.0), "a short history is padded with the first sample"
    for _ in range(3):
        last = obs_src.observe(obs_src.capture())
    assert last.q_history[:, 0].tolist() == [2.0, 3.0, 4.0] and last.privileged is None
