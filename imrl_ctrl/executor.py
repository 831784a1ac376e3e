"""The executor on simulated time: a policy loop (~10 Hz) that plans and certifies a segment per
target, and a servo loop (500 Hz) that samples the committed segment and commands the backend, in
one process on one clock (deterministic for a seed, as fast as the physics allows).

Lifecycle: IDLE -> RUNNING -> STOPPING -> STOPPED | FAULTED. The executor owns the backend and
deadline watchdogs; an exception in the policy, the pipeline or the backend is a fault: the robot
is stopped and the state is FAULTED, with the exception named. ``imrl_ctrl.realtime`` runs the same
two loops in two processes on the wall clock.
"""

from __future__ import annotations

import abc
import enum
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imrl_ctrl.backends.base import Backend, BackendError
from imrl_ctrl.clock import Clock
from imrl_ctrl.config import ExecutorConfig
from imrl_ctrl.rate import RateLoop
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import FloatArray, JointTarget, ObservationSource, Policy, RobotState, Setpoint, frozen_array
from safety.pipeline import Outcome, Pipeline, Plan, Verdict


class State(enum.Enum):
    IDLE = "IDLE"
    RUNNING = "RUNNING"
    STOPPING = "STOPPING"
    STOPPED = "STOPPED"
    FAULTED = "FAULTED"


@dataclass
class SegmentResult:
    """How a ``run_until`` ended: ``reason`` is 'done', 'timeout' or 'fault'."""

    reason: str
    t_end: float
    last_target: JointTarget | None


def raised(what: str, err: BaseException) -> str:
    return f"{what} raised {type(err).__name__}: {err}"


class StepError(Exception):
    """A policy step failed; the message is the fault reason (which part raised what)."""


def guarded(what: str, fn: Callable[[], object]) -> object:
    """``fn()``, with any exception turned into a StepError naming ``what``."""
    try:
        return fn()
    except Exception as err:
        raise StepError(raised(what, err)) from err


class Lifecycle(abc.ABC):
    """What both executors share: the state machine, fault handling, the start and the bookkeeping
    of the verdicts of each new target. A subclass says what its clock and its stop are."""

    def __init__(self, policy: Policy, observer: ObservationSource, pipeline: Pipeline, telemetry: Telemetry) -> None:
        self.policy, self.observer, self.pipeline, self.telemetry = policy, observer, pipeline, telemetry
        self.state = State.IDLE
        self.fault: str | None = None
        self.policy_steps = 0
        self.rejected_targets = 0
        self.inference_s: list[float] = []
        self._last_target: JointTarget | None = None

    @abc.abstractmethod
    def now(self) -> float: ...

    @abc.abstractmethod
    def _stop_robot(self, reason: str) -> None: ...

    def _begin(self, backend: Backend) -> tuple[RobotState, float] | None:
        """IDLE -> RUNNING from the robot's measured state; None (FAULTED, nothing commanded) when the
        layer cannot certify any motion from there."""
        if self.state is not State.IDLE:
            raise RuntimeError(f"executor can only start from IDLE, it is {self.state.value}")
        st = backend.read_state()
        now = self.now()
        verdict = self.pipeline.reset(np.asarray(st.q), now)
        self.state = State.RUNNING
        if not verdict.ok:
            self._intervention(now, verdict)
            self._fault(verdict.reason)
            return None
        return st, now

    def _fault(self, reason: str) -> None:
        self.fault = reason
        try:
            self._stop_robot(reason)
        finally:
            self.state = State.FAULTED
            self.telemetry.event(self.now(), "fault", reason=reason)
            self.telemetry.event(self.now(), "state", state=self.state.value)

    def _ended(
        self, reason: str | None, done: Callable[[JointTarget | None], bool], now: float, t_end: float
    ) -> SegmentResult | None:
        """How a ``run_until`` iteration ends it: a fault (``reason``), done, the timeout, or None."""
        if reason is not None:
            self._fault(reason)
            return SegmentResult("fault", now, self._last_target)
        if done(self._last_target):
            return SegmentResult("done", now, self._last_target)
        if now >= t_end:
            return SegmentResult("timeout", now, self._last_target)
        return None

    def fail(self, reason: str) -> None:
        """Fault from outside the loops (e.g. the world became unreachable): the robot stopped, FAULTED."""
        if self.state is State.RUNNING:
            self._fault(reason)

    def _intervention(self, now: float, v: Verdict) -> None:
        outcome = v.outcome.value if v.outcome is not None else ""
        self.telemetry.event(
            now, "intervention", stage=v.stage, outcome=outcome, reason=v.reason, magnitude=round(v.magnitude, 6)
        )

    def _record_plan(self, now: float, plan: Plan) -> None:
        for v in plan.verdicts:
            if not v.ok:
                self._intervention(now, v)
        if plan.verdict.outcome is Outcome.REJECTED:
            self.rejected_targets += 1

    def new_segment(self, seed: int | None = None) -> None:
        """Between scoops: the policy is reset with ``seed``, the observation history cleared, the
        spoon emptied; the robot keeps following its committed segment (and holds at its end)."""
        self.policy.reset(seed=seed)
        self._last_target = None
        self.observer.reset()
        self.pipeline.new_segment()


class Executor(Lifecycle):
    def __init__(
        self,
        backend: Backend,
        policy: Policy,
        observer: ObservationSource,
        pipeline: Pipeline,
        clock: Clock,
        config: ExecutorConfig,
        telemetry: Telemetry,
    ) -> None:
        super().__init__(policy, observer, pipeline, telemetry)
        self.backend, self.clock, self.cfg = backend, clock, config
        self.servo_period_s = 1.0 / config.servo_hz
        self.policy_period_s = 1.0 / config.policy_hz
        self.loop: RateLoop | None = None
        self._next_policy_t = 0.0
        self._prev_q: FloatArray | None = None  # the last setpoint commanded (the tracking watchdog's)

    def now(self) -> float:
        return self.clock.now()

    def _stop_robot(self, reason: str) -> None:
        self.backend.stop(reason)

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        self.loop = RateLoop(self.clock, self.servo_period_s, t0=self.clock.now())
        begun = self._begin(self.backend)
        if begun is None:
            return
        _, now = begun
        self._next_policy_t = now
        self.telemetry.event(now, "state", state=self.state.value)

    def stop(self) -> None:
        """Normal end: STOPPING, the robot stopped, STOPPED (a FAULTED executor stays FAULTED)."""
        if self.state in (State.STOPPED, State.FAULTED, State.IDLE):
            self.backend.stop("executor stopped")
            return
        self.state = State.STOPPING
        self.backend.stop("executor stopped")
        self.state = State.STOPPED
        self.telemetry.event(self.clock.now(), "state", state=self.state.value)

    def new_segment(self, seed: int | None = None) -> None:
        super().new_segment(seed)
        self._next_policy_t = self.clock.now()

    # --- the loops --------------------------------------------------------------------------------
    def _policy_step(self, now: float, tick_t: float) -> None:
        t0 = time.perf_counter()
        target = guarded("policy", lambda: self.policy.act(self.observer.observe(self.observer.capture())))
        self.inference_s.append(time.perf_counter() - t0)
        self.policy_steps += 1
        if target is None:  # the policy had nothing to say this period
            return
        if not isinstance(target, JointTarget):
            raise StepError(f"policy returned {type(target).__name__}, not a JointTarget or None")
        self._last_target = target
        plan = guarded("planning", lambda: self._plan(target, now, tick_t))
        self._record_plan(now, plan)  # type: ignore[arg-type]

    def _plan(self, target: JointTarget, now: float, tick_t: float) -> Plan:
        """Plan and certify a segment that takes over at this servo tick (``tick_t``, its deadline)."""
        plan = self.pipeline.plan(target.q, target.t_obs, now, tick_t)
        if plan.segment is not None:
            self.pipeline.committed_to(plan.segment, self.pipeline.follower.offer(plan.segment, tick_t))
        return plan

    def run_until(self, done: Callable[[JointTarget | None], bool], timeout_s: float) -> SegmentResult:
        """Run both loops until ``done(last_target)`` is true, ``timeout_s`` passes, or a fault."""
        if self.state is not State.RUNNING or self.loop is None:
            raise RuntimeError(f"executor is {self.state.value}, not RUNNING: call start() first")
        loop = self.loop
        t_end = self.clock.now() + timeout_s
        while True:
            t_wait = time.perf_counter()
            tick = loop.wait()
            dt_wait = time.perf_counter() - t_wait
            now = tick.actual
            dt_policy = 0.0
            if now >= self._next_policy_t - 1e-9:
                behind = max(0, int((now - self._next_policy_t) // self.policy_period_s))
                self._next_policy_t += self.policy_period_s * (1 + behind)
                t0 = time.perf_counter()
                try:
                    self._policy_step(now, tick.scheduled)
                except StepError as err:  # a policy or planner bug stops the robot and the run, with its reason
                    self._fault(str(err))
                    return SegmentResult("fault", now, self._last_target)
                dt_policy = time.perf_counter() - t0
            reason = self._servo_tick(tick.scheduled, tick.actual, tick.lateness, dt_policy, dt_wait)
            if reason is None:
                reason = self.pipeline.watchdog.deadlines(loop.consecutive_late)
            if (end := self._ended(reason, done, now, t_end)) is not None:
                return end

    def _servo_tick(
        self, scheduled: float, now: float, lateness: float, dt_policy: float, dt_wait: float
    ) -> str | None:
        """Sample, check, command, record; the fault reason or None."""
        t0 = time.perf_counter()
        try:
            out = self.pipeline.step(scheduled)  # the plan's time: a late tick samples its own slot
        except Exception as err:
            return raised("the safety layer", err)
        t1 = time.perf_counter()
        for v in out.verdicts:
            self._intervention(now, v)
        if out.stop:
            return "safety layer stopped the robot: " + "; ".join(v.reason for v in out.verdicts)
        sp = Setpoint(t=now, q=frozen_array(out.q), dq=frozen_array(out.dq), ddq=frozen_array(out.ddq))
        try:
            self.backend.command(sp)
            state = self.backend.read_state()
        except BackendError as err:
            self.pipeline.watchdog.backend(False, str(err))
            return f"backend error: {err}"
        except Exception as err:
            return raised("the backend", err)
        t2 = time.perf_counter()
        tm = self.pipeline.times
        self.telemetry.tick(
            (
                scheduled,
                now,
                lateness,
                dt_policy,
                t1 - t0,
                t2 - t1,
                dt_wait,
                tm.validate,
                tm.level_ik,
                tm.timing,
                tm.certify,
                tm.samples,
                float(out.mode),
                float(out.loaded),
                dt_wait,
                float(self.pipeline.follower.current.id),
            ),
            (
                out.goal if out.goal is not None else out.q,
                out.q,
                out.dq,
                out.ddq,
                np.asarray(state.q),
                np.asarray(state.dq),
            ),
        )
        tm.clear()
        prev, self._prev_q = self._prev_q, out.q
        reason = self.pipeline.watchdog.backend(state.protective_stop, state.fault)
        if reason is None and prev is not None:
            reason = self.pipeline.watchdog.tracking(np.asarray(state.q), prev)
        return reason
