"""Certify ahead (safety/pipeline.py, safety/segment.py): every committed segment's stops are safe,
an uncertifiable segment is never commanded, and a planning or backend exception faults the run."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imrl_ctrl import config
from imrl_ctrl.clock import FakeClock
from imrl_ctrl.config import ExecutorConfig
from imrl_ctrl.executor import Executor
from imrl_ctrl.executor import State as RunState
from imrl_ctrl.safety_layer import build_pipeline
from imrl_ctrl.sim.bowls import make_bowl
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import JOINT_NAMES, BackendInfo, JointTarget, Observation, RobotState, Setpoint, frozen_array
from safety.pipeline import Outcome, SafetyPipeline
from safety.segment import Mode, Segment
from safety.timing import State

DT, PERIOD = 0.002, 0.1
BOWL_ORIGIN = np.array([0.15, -0.30, 0.0])
HOME = np.array([0.744, -1.209, 1.689, 1.541, 0.904, -0.664])  # spoon 10 cm above the rim
BELOW_TABLE = np.array([1.043, -0.797, 1.715, 0.77, 1.059, -0.237])
IN_BOWL = np.array([1.519, -0.851, 1.089, 1.31, 1.487, 0.271])


@cache
def _scene() -> tuple[config.RobotConfig, Any]:
    return config.load_robot(), make_bowl(config.load_bowl("white_circular"))


def _pipeline(q0: np.ndarray = HOME) -> SafetyPipeline:
    robot, bowl = _scene()
    pipe = build_pipeline("default", robot, bowl, BOWL_ORIGIN, 0.0, DT, PERIOD)
    assert isinstance(pipe, SafetyPipeline)
    assert pipe.reset(q0, 0.0).ok
    return pipe


def _safe(pipe: SafetyPipeline, q: np.ndarray) -> bool:
    """q within the position limits, clear of bowl and table by the margins (the exact distances)
    and the tip in the workspace: the safe set, judged without the certifier's boxes."""
    lim, cart = pipe.limits, pipe.cart
    if (q < lim.position_min - 1e-9).any() or (q > lim.position_max + 1e-9).any():
        return False
    c = pipe.collision.clearances(q)
    if min(c.spoon_bowl_m, c.spoon_table_m) < cart.spoon_margin_m - 1e-6:
        return False
    if min(c.arm_bowl_m, c.arm_table_m) < cart.arm_margin_m - 1e-6:
        return False
    pipe.kin.forward(q)
    return cart.workspace_excess_m(pipe.kin.tip_position()) <= 1e-9


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(
    mix=st.floats(0.0, 1.0),
    push=st.floats(-0.3, 0.3),
    joint=st.integers(0, 5),
)
def test_every_stop_of_a_committed_segment_lies_in_the_safe_set(mix: float, push: float, joint: int) -> None:
    """Targets between home and a pose in the bowl, pushed along one joint (many lead into the bowl
    wall, the floor or the table): in each committed segment, the jerk-limited stop from every
    checkpoint (20 ms apart) and the segment's own rows stay in the safe set."""
    pipe = _pipeline()
    target = HOME + mix * (IN_BOWL - HOME)
    target[joint] += push
    plan = pipe.plan(target, 0.0, 0.0)
    seg = plan.segment
    if seg is None:
        assert plan.verdict.outcome is Outcome.REJECTED
        return
    tracked = np.flatnonzero(seg.mode == Mode.TRACK)
    for i in [*tracked[:: pipe.checkpoint_ticks], tracked[-1]] if tracked.size else []:
        stop = pipe.timing.braking_trajectory(State(seg.q[i].copy(), seg.dq[i].copy(), seg.ddq[i].copy()))
        for t in np.linspace(0.0, stop.duration_s, 12):
            assert _safe(pipe, stop.position(float(t))), (i, t)
    for q in seg.q[::10]:
        assert _safe(pipe, q)
    assert _safe(pipe, seg.q[-1]) and not seg.dq[-1].any()


def test_toward_an_unsafe_target_the_robot_creeps_to_the_margin_and_never_past_it() -> None:
    """Toward a target below the table each plan is cut to its certified stop (MODIFIED): the spoon
    approaches the bowl's 1 mm margin ever more slowly and never crosses it."""
    pipe = _pipeline()
    outcomes, worst = [], np.inf
    for k in range(1500):
        now = k * DT
        if k % 50 == 0:
            outcomes.append(pipe.submit(BELOW_TABLE, now, now).outcome)
        out = pipe.step(now)
        assert not out.stop
        if k % 10 == 0:
            assert _safe(pipe, out.q), k
            worst = min(worst, pipe.collision.clearances(out.q).spoon_bowl_m)
    assert outcomes.count(Outcome.MODIFIED) >= 20
    assert pipe.cart.spoon_margin_m - 1e-6 <= worst < pipe.cart.spoon_margin_m + 0.001


def test_an_uncertifiable_segment_is_never_commanded() -> None:
    """Once nothing can be certified, every new target is REJECTED: the robot follows the committed
    segment, row for row, into its certified stop and rests at its end, within every limit."""
    from safety.certify import Certificate

    pipe = _pipeline()
    far = HOME + np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert pipe.submit(far, 0.0, 0.0).outcome is Outcome.ACCEPTED
    seg = pipe.committed
    for k in range(20):
        pipe.step(k * DT)
    no = Certificate(False, "box", "forced to fail")
    pipe.certifier.path = lambda *a, **k: no  # type: ignore[method-assign]
    pipe.certifier.state = lambda *a, **k: no  # type: ignore[method-assign]
    pipe.certifier.step = lambda *a, **k: no  # type: ignore[method-assign]
    for k in range(20, 400):
        now = k * DT
        if k % 50 == 0:
            v = pipe.submit(HOME - 0.2, now, now)
            assert v.outcome is Outcome.REJECTED and "cannot certify" in v.reason
        out = pipe.step(now)
        assert not out.stop and pipe.follower.current is seg
        np.testing.assert_array_equal(out.q, seg.q[seg.index(now)])
    assert seg.mode[-1] == Mode.HOLD and not out.dq.any()
    np.testing.assert_array_equal(out.q, seg.q[-1])
    assert Mode.BRAKE in set(seg.mode.tolist())  # the horizon ended in its certified stop


def test_a_segment_that_arrives_late_or_from_another_base_is_refused() -> None:
    pipe = _pipeline()
    f = pipe.follower
    late = pipe.plan(HOME + 0.05, 0.0, 0.0).segment
    assert late is not None and not f.offer(late, 1.0)  # its first tick is long past
    other = Segment.rest(HOME, 0.01, DT, seg_id=77)
    other = Segment(78, 0.01, DT, other.q, other.dq, other.ddq, other.mode, other.dips, base_id=76)
    assert not f.offer(other, 0.0)  # planned from a segment the follower does not follow
    assert f.refused == 2 and f.current.id == 0


class _Backend:
    def __init__(self, raise_on: int = 0) -> None:
        self.info = BackendInfo("fake", 6, JOINT_NAMES, DT)
        self.q, self.n, self.raise_on, self.stops = HOME.copy(), 0, raise_on, []

    def __enter__(self) -> _Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop("closed")

    def read_state(self) -> RobotState:
        return RobotState(0.0, frozen_array(self.q), frozen_array(np.zeros(6)))

    def command(self, sp: Setpoint) -> Setpoint:
        self.n += 1
        if self.n == self.raise_on:
            raise ZeroDivisionError("a bug in the backend")
        self.q = np.array(sp.q)
        return sp

    def stop(self, reason: str) -> None:
        self.stops.append(reason)


class _Observer:
    def capture(self) -> float:
        return 0.0

    def observe(self, snap: Any) -> Observation:
        return Observation(0.0, frozen_array(HOME), frozen_array(np.zeros(6)), frozen_array(HOME[None]))

    def reset(self) -> None:
        pass


class _Hold:
    name, needs_frames = "hold", False

    def reset(self, *, seed: int | None = None) -> None:
        del seed

    def act(self, obs: Observation) -> JointTarget:
        return JointTarget(obs.t, HOME + 0.01)


@pytest.mark.parametrize("where", ["planning", "backend"])
def test_an_exception_in_planning_or_the_backend_faults_with_the_robot_stopped(where: str) -> None:
    pipe = _pipeline()
    backend = _Backend(raise_on=30 if where == "backend" else 0)
    if where == "planning":

        def broken(*a: object, **k: object) -> None:
            raise ValueError("a bug in the planner")

        pipe.plan = broken  # type: ignore[method-assign]
    clock = FakeClock()
    ex = Executor(backend, _Hold(), _Observer(), pipe, clock, ExecutorConfig(), Telemetry())
    ex.start()
    res = ex.run_until(lambda _t: False, 1.0)
    assert res.reason == "fault" and ex.state is RunState.FAULTED
    want = "planning raised ValueError" if where == "planning" else "the backend raised ZeroDivisionError"
    assert want in (ex.fault or ""), ex.fault
    assert backend.stops, "the robot was not stopped"


def test_a_segment_planned_from_a_pending_one_does_not_skip_it() -> None:
    """Two plans in quick succession (a scoop's end and the next one's first target): the second
    was planned from the first's state at its own, later switch time, so it may not replace the
    first before the first has started; the robot follows the first, and the next plan starts from it."""
    from safety.limits import JointLimits
    from safety.segment import Segment, SegmentFollower

    dt = 0.002
    follower = SegmentFollower(JointLimits.ur3e(), dt)
    q0 = np.zeros(6)
    follower.reset(Segment.rest(q0, 0.0, dt, seg_id=1))
    first = Segment.rest(q0 + 0.001, 0.10, dt, seg_id=2)
    first = Segment(2, 0.10, dt, first.q, first.dq, first.ddq, first.mode, first.dips, base_id=1)
    assert follower.offer(first, now=0.05)
    second = Segment(3, 0.14, dt, first.q + 0.001, first.dq, first.ddq, first.mode, first.dips, base_id=2)
    assert not follower.offer(second, now=0.06), "it would skip the pending segment's rows"
    assert follower.sample(0.10).segment_id == 2
    # once the first runs, a segment planned from it is taken
    assert follower.offer(second, now=0.12)
    assert follower.sample(0.14).segment_id == 3
