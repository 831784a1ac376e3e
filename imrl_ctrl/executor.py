"""The executor: a policy loop (~10 Hz) that hands its latest joint target to a servo loop
(500 Hz) that runs the safety pipeline and commands the backend.

Lifecycle: IDLE -> RUNNING -> STOPPING -> STOPPED | FAULTED. In simulation both loops run in
one thread on the SimClock (deterministic for a seed); with ``realtime`` the policy runs in its
own thread, so the servo loop never waits on inference: it takes the newest target when one
has arrived and keeps servoing the last safe one otherwise.
"""

from __future__ import annotations

import enum
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from imrl_ctrl.backends.base import Backend, BackendError
from imrl_ctrl.clock import Clock
from imrl_ctrl.config import ExecutorConfig
from imrl_ctrl.rate import RateLoop
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import JointTarget, Observation, Setpoint, frozen_array
from safety.pipeline import Outcome, Pipeline, Verdict


class Policy(Protocol):
    name: str
    needs_frames: bool

    def reset(self, *, seed: int | None = None) -> None: ...

    def act(self, obs: Observation) -> JointTarget | None:
        """Pure compute: no I/O, no sleep. None: no target this period (the policy is silent)."""
        ...


#: in realtime mode, how long a thread may hold the GIL before the servo loop can take it [s]
GIL_SWITCH_INTERVAL_S = 1e-4


class ObservationSource(Protocol):
    """Where observations come from: ``capture`` is cheap and runs in the servo loop; ``observe``
    (rendering, history) may run in the policy thread."""

    def capture(self) -> Any: ...

    def observe(self, snapshot: Any) -> Observation: ...

    def reset(self) -> None: ...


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


class _PolicyThread:
    """Realtime mode: runs observe + act off the servo thread; newest snapshot in, newest target out."""

    def __init__(self, policy: Policy, observer: ObservationSource, on_error: Callable[[BaseException], None]) -> None:
        self._policy, self._observer, self._on_error = policy, observer, on_error
        self._cv = threading.Condition()
        self._snap: Any = None
        self._target: JointTarget | None = None
        self._stop = False
        self._busy = False
        self.inference_s: list[float] = []
        self._thread = threading.Thread(target=self._loop, name="policy", daemon=True)
        self._thread.start()

    def post(self, snap: Any) -> None:
        with self._cv:
            self._snap = snap  # a newer snapshot replaces one not yet taken
            self._cv.notify()

    def take(self) -> JointTarget | None:
        with self._cv:
            t, self._target = self._target, None
            return t

    def drain(self, timeout_s: float = 5.0) -> None:
        """Wait until the thread holds no snapshot and is not acting (between scoops), then drop
        any target it produced: the next segment starts clean."""
        with self._cv:
            self._cv.wait_for(lambda: self._snap is None and not self._busy, timeout=timeout_s)
            self._target = None

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=2.0)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._snap is None and not self._stop:
                    self._cv.wait()
                if self._stop or self._snap is None:
                    return
                snap, self._snap = self._snap, None
                self._busy = True
            try:
                t0 = time.perf_counter()
                target = self._policy.act(self._observer.observe(snap))
                self.inference_s.append(time.perf_counter() - t0)
            except Exception as err:  # a policy bug must stop the robot, not kill the thread silently
                self._on_error(err)
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()
                return
            with self._cv:
                self._target = target
                self._busy = False
                self._cv.notify_all()


class Executor:
    def __init__(
        self,
        backend: Backend,
        policy: Policy,
        observer: ObservationSource,
        pipeline: Pipeline,
        clock: Clock,
        config: ExecutorConfig,
        telemetry: Telemetry,
        realtime: bool = False,
    ) -> None:
        self.backend, self.policy, self.observer, self.pipeline = backend, policy, observer, pipeline
        self.clock, self.cfg, self.telemetry, self.realtime = clock, config, telemetry, realtime
        self.state = State.IDLE
        self.servo_period_s = 1.0 / config.servo_hz
        self.policy_period_s = 1.0 / config.policy_hz
        self.loop: RateLoop | None = None
        self.fault: str | None = None
        self._next_policy_t = 0.0
        self._last_target: JointTarget | None = None
        self._thread: _PolicyThread | None = None
        self._thread_error: BaseException | None = None
        self.policy_steps = 0
        self.rejected_targets = 0
        self.inference_s: list[float] = []
        self._switch_interval = sys.getswitchinterval()

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        if self.state is not State.IDLE:
            raise RuntimeError(f"executor can only start from IDLE, it is {self.state.value}")
        st = self.backend.read_state()
        now = self.clock.now()
        verdict = self.pipeline.reset(np.asarray(st.q), now)
        self.loop = RateLoop(self.clock, self.servo_period_s, t0=now)
        if not verdict.ok:  # the layer cannot certify any motion from here: do not start
            self.state = State.RUNNING
            self._intervention(now, verdict)
            self._fault(verdict.reason)
            return
        self._next_policy_t = now
        if self.realtime:
            # The policy thread shares the GIL with the servo loop: with CPython's default 5 ms
            # switch interval a busy policy could hold the servo for 5 ms at a time (2.5 periods).
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
            self._thread = _PolicyThread(self.policy, self.observer, self._on_thread_error)
        self.state = State.RUNNING
        self.telemetry.event(now, "state", state=self.state.value)

    def _on_thread_error(self, err: BaseException) -> None:
        self._thread_error = err

    def _close_thread(self) -> None:
        if self._thread is not None:
            self._thread.close()
            self.inference_s.extend(self._thread.inference_s)
            self._thread = None
            sys.setswitchinterval(self._switch_interval)

    def stop(self) -> None:
        """Normal end: STOPPING, the robot stopped, STOPPED (a FAULTED executor stays FAULTED)."""
        self._close_thread()
        if self.state in (State.STOPPED, State.FAULTED, State.IDLE):
            self.backend.stop("executor stopped")
            return
        self.state = State.STOPPING
        self.backend.stop("executor stopped")
        self.state = State.STOPPED
        self.telemetry.event(self.clock.now(), "state", state=self.state.value)

    def _fault(self, reason: str) -> None:
        self.fault = reason
        self.backend.stop(reason)
        self._close_thread()
        self.state = State.FAULTED
        self.telemetry.event(self.clock.now(), "fault", reason=reason)
        self.telemetry.event(self.clock.now(), "state", state=self.state.value)

    def new_segment(self, seed: int | None = None) -> None:
        """Between scoops: the policy (once its thread is idle) is reset with ``seed`` and the
        observation history cleared; the servo keeps holding the last safe target."""
        if self._thread is not None:
            self._thread.drain()
        self.policy.reset(seed=seed)
        self._last_target = None
        self.observer.reset()
        self.pipeline.new_segment()
        now = self.clock.now()
        self._next_policy_t = now

    # --- the loops --------------------------------------------------------------------------------
    def _policy_step(self, now: float) -> None:
        snap = self.observer.capture()
        if self._thread is not None:
            self._thread.post(snap)
            return
        t0 = time.perf_counter()
        target = self.policy.act(self.observer.observe(snap))
        self.inference_s.append(time.perf_counter() - t0)
        self._submit(target, now)

    def _submit(self, target: JointTarget | None, now: float) -> None:
        self.policy_steps += 1
        if target is None:  # the policy had nothing to say this period
            return
        self._last_target = target
        verdict = self.pipeline.submit(target.q, target.t_obs, now)
        if not verdict.ok:
            if verdict.outcome is Outcome.REJECTED:
                self.rejected_targets += 1
            self._intervention(now, verdict)

    def _intervention(self, now: float, v: Verdict) -> None:
        self.telemetry.event(now, "intervention", stage=v.stage, reason=v.reason, magnitude=round(v.magnitude, 6))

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
            if self._thread_error is not None:
                self._fault(f"policy raised {type(self._thread_error).__name__}: {self._thread_error}")
                return SegmentResult("fault", now, self._last_target)
            if now >= self._next_policy_t - 1e-9:
                behind = max(0, int((now - self._next_policy_t) // self.policy_period_s))
                self._next_policy_t += self.policy_period_s * (1 + behind)
                t0 = time.perf_counter()
                try:
                    self._policy_step(now)
                except Exception as err:  # a policy bug stops the robot and the run, with its reason
                    self._fault(f"policy raised {type(err).__name__}: {err}")
                    return SegmentResult("fault", now, self._last_target)
                dt_policy = time.perf_counter() - t0
            if self._thread is not None:
                target = self._thread.take()
                if target is not None:
                    self._submit(target, now)
            t0 = time.perf_counter()
            out = self.pipeline.step(now)
            t1 = time.perf_counter()
            for v in out.verdicts:
                self._intervention(now, v)
            if out.stop:
                self._fault("safety layer stopped the robot: " + "; ".join(v.reason for v in out.verdicts))
                return SegmentResult("fault", now, self._last_target)
            sp = Setpoint(t=now, q=frozen_array(out.q), dq=frozen_array(out.dq), ddq=frozen_array(out.ddq))
            try:
                self.backend.command(sp)
                state = self.backend.read_state()
            except BackendError as err:
                self.pipeline.watchdog.backend(False, str(err))
                self._fault(f"backend error: {err}")
                return SegmentResult("fault", now, self._last_target)
            t2 = time.perf_counter()
            goal = out.goal if out.goal is not None else out.q
            tm = self.pipeline.times
            self.telemetry.tick(
                (
                    tick.scheduled,
                    tick.actual,
                    tick.lateness,
                    dt_policy,
                    t1 - t0 + tm.validate + tm.level_ik,
                    t2 - t1,
                    dt_wait,
                    tm.validate,
                    tm.level_ik,
                    tm.timing,
                    tm.certify,
                    tm.samples,
                    float(out.mode),
                    float(out.loaded),
                ),
                (goal, out.q, out.dq, out.ddq, np.asarray(state.q), np.asarray(state.dq)),
            )
            tm.clear()
            reason = self.pipeline.watchdog.backend(state.protective_stop, state.fault)
            if reason is not None:
                self._fault(reason)
                return SegmentResult("fault", now, self._last_target)
            reason = self.pipeline.watchdog.deadlines(loop.consecutive_late)
            if reason is not None:
                self._fault(reason)
                return SegmentResult("fault", now, self._last_target)
            if done(self._last_target):
                return SegmentResult("done", now, self._last_target)
            if now >= t_end:
                return SegmentResult("timeout", now, self._last_target)
