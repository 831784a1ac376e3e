"""Executor logic on a fake clock and a fake backend (no physics): lifecycle, holding on bad
targets, faults that stop the robot. The real MuJoCo loop is covered in tests/sim."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from imrl_ctrl.clock import FakeClock
from imrl_ctrl.config import ExecutorConfig
from imrl_ctrl.executor import Executor, State
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import JOINT_NAMES, BackendInfo, JointTarget, Observation, RobotState, Setpoint, frozen_array
from safety.limits import JointLimits
from safety.pipeline import MinimalPipeline, Verdict

Q0 = np.array([0.5, -1.2, 1.7, 1.5, 0.9, -0.6])


class FakeBackend:
    """A perfect servo: the measured state is the last setpoint."""

    def __init__(self, clock: FakeClock) -> None:
        self.info = BackendInfo("fake", 6, JOINT_NAMES, 0.002)
        self.clock = clock
        self.q = Q0.copy()
        self.sent: list[Setpoint] = []
        self.stops: list[str] = []
        self.protective_stop = False

    def __enter__(self) -> FakeBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop("closed")

    def read_state(self) -> RobotState:
        return RobotState(self.clock.now(), frozen_array(self.q), frozen_array(np.zeros(6)), self.protective_stop)

    def command(self, sp: Setpoint) -> Setpoint:
        self.sent.append(sp)
        self.q = np.array(sp.q)
        return sp

    def stop(self, reason: str) -> None:
        self.stops.append(reason)


class FakeObserver:
    def __init__(self, clock: FakeClock, backend: FakeBackend) -> None:
        self.clock, self.backend = clock, backend

    def capture(self) -> tuple[float, np.ndarray]:
        return self.clock.now(), self.backend.q.copy()

    def observe(self, snap: Any) -> Observation:
        t, q = snap
        return Observation(t=t, q=frozen_array(q), dq=frozen_array(np.zeros(6)), q_history=frozen_array(q[None]))

    def reset(self) -> None:
        pass


class ScriptPolicy:
    """Outputs the targets of a function of time; ``done`` after ``done_after_s``."""

    name = "script"
    needs_frames = False

    def __init__(self, fn: Any, done_after_s: float = 1e9) -> None:
        self.fn, self.done_after_s, self.calls = fn, done_after_s, 0

    def reset(self, *, seed: int | None = None) -> None:
        self.calls = 0

    def act(self, obs: Observation) -> JointTarget:
        self.calls += 1
        return JointTarget(obs.t, np.asarray(self.fn(obs.t)), done=obs.t >= self.done_after_s)


def _make(policy: ScriptPolicy) -> tuple[Executor, FakeBackend, Telemetry]:
    clock = FakeClock()
    backend = FakeBackend(clock)
    limits = JointLimits.ur3e()
    pipe = MinimalPipeline(limits, 0.002, 0.1, 0.3)
    tel = Telemetry()
    ex = Executor(backend, policy, FakeObserver(clock, backend), pipe, clock, ExecutorConfig(), tel)
    return ex, backend, tel


def test_lifecycle_and_policy_rate() -> None:
    goal = Q0 + 0.1
    ex, backend, tel = _make(ScriptPolicy(lambda t: goal, done_after_s=1.0))
    assert ex.state is State.IDLE
    ex.start()
    assert ex.state is State.RUNNING
    res = ex.run_until(lambda tgt: tgt is not None and tgt.done, timeout_s=5.0)
    assert res.reason == "done"
    assert ex.policy_steps == 11  # 10 Hz from t = 0 to t = 1.0 inclusive
    assert tel.ticks == len(backend.sent) == 501  # 500 Hz
    np.testing.assert_allclose(backend.q, goal, atol=1e-6)  # it got there
    ex.stop()
    assert ex.state is State.STOPPED and backend.stops


def test_bad_targets_are_dropped_and_the_robot_holds_the_last_safe_one() -> None:
    good = Q0 + 0.05

    def fn(t: float) -> np.ndarray:
        return good if t < 0.5 else np.array([np.nan, 0, 0, 0, 0, 0])

    ex, backend, tel = _make(ScriptPolicy(fn))
    ex.start()
    res = ex.run_until(lambda tgt: False, timeout_s=1.5)
    assert res.reason == "timeout" and ex.state is State.RUNNING
    assert ex.rejected_targets == 11  # policy ticks at t = 0.5, 0.6, ..., 1.5
    np.testing.assert_allclose(backend.q, good, atol=1e-6)
    assert all(np.all(np.isfinite(sp.q)) for sp in backend.sent)
    reasons = [e["reason"] for e in tel.events if e["kind"] == "intervention"]
    assert reasons and all("not finite" in r for r in reasons)


def test_policy_exception_faults_and_stops_the_robot() -> None:
    def fn(t: float) -> np.ndarray:
        if t > 0.25:
            raise RuntimeError("model exploded")
        return Q0

    ex, backend, tel = _make(ScriptPolicy(fn))
    ex.start()
    res = ex.run_until(lambda tgt: False, timeout_s=2.0)
    assert res.reason == "fault" and ex.state is State.FAULTED
    assert ex.fault is not None and "model exploded" in ex.fault
    assert backend.stops and "model exploded" in backend.stops[0]
    assert any(e["kind"] == "fault" for e in tel.events)
    with pytest.raises(RuntimeError, match="FAULTED"):
        ex.run_until(lambda tgt: False, timeout_s=1.0)


def test_protective_stop_faults() -> None:
    ex, backend, _ = _make(ScriptPolicy(lambda t: Q0))
    ex.start()
    ex.run_until(lambda tgt: False, timeout_s=0.2)
    backend.protective_stop = True
    res = ex.run_until(lambda tgt: False, timeout_s=1.0)
    assert res.reason == "fault" and ex.fault == "protective stop"


def test_start_twice_is_an_error() -> None:
    ex, _, _ = _make(ScriptPolicy(lambda t: Q0))
    ex.start()
    with pytest.raises(RuntimeError, match="IDLE"):
        ex.start()


class _RefusingPipeline(MinimalPipeline):
    """A pipeline that cannot certify the start pose."""

    def reset(self, q: np.ndarray, now: float) -> Verdict:
        super().reset(q, now)
        return Verdict("certify", False, "the start configuration is not safe: test")


def test_a_start_the_layer_refuses_faults_before_any_command() -> None:
    clock = FakeClock()
    backend = FakeBackend(clock)
    tel = Telemetry()
    pipe = _RefusingPipeline(JointLimits.ur3e(), 0.002, 0.1, 0.3)
    ex = Executor(backend, ScriptPolicy(lambda t: Q0), FakeObserver(clock, backend), pipe, clock, ExecutorConfig(), tel)
    ex.start()
    assert ex.state is State.FAULTED
    assert ex.fault is not None and "start configuration is not safe" in ex.fault
    assert backend.sent == [] and backend.stops  # nothing commanded, the robot told to stop
    assert any(e["kind"] == "intervention" and e["stage"] == "certify" for e in tel.events)
    with pytest.raises(RuntimeError, match="FAULTED"):
        ex.run_until(lambda _t: False, 1.0)


def test_a_silent_policy_sends_no_target() -> None:
    """act() may return None (nothing this period): the executor submits nothing and keeps holding."""
    clock = FakeClock()
    backend = FakeBackend(clock)
    pipe = MinimalPipeline(JointLimits.ur3e(), 0.002, 0.1, 0.3)

    class Silent(ScriptPolicy):
        def act(self, obs: Observation) -> JointTarget | None:  # type: ignore[override]
            self.calls += 1
            return None

    pol = Silent(lambda t: Q0)
    ex = Executor(backend, pol, FakeObserver(clock, backend), pipe, clock, ExecutorConfig(), Telemetry())
    ex.start()
    res = ex.run_until(lambda _t: False, 0.5)
    assert res.reason == "timeout" and res.last_target is None
    assert pol.calls >= 5
    np.testing.assert_allclose(backend.q, Q0, atol=1e-12)
