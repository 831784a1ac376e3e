"""The executor on the wall clock: the policy side here, the servo loop in its own process.

    policy process (this one)                              servo process (forked)
    ---------------------------------------------------    -------------------------------------
    policy loop, 10 Hz:                                    servo loop, 500 Hz (gc off, own CPU,
      snapshot -> mirror MjData -> render -> act()          SCHED_FIFO when granted):
      -> validate, level IK, plan + certify a segment        newest segment -> sample -> last line
         switching in ``switch_lead_s`` ahead  --segments--> -> backend.command -> read_state
      <-------------------------------------- state, snapshots -- watchdogs (backend, deadlines,
      heartbeat ------------------------------------------->     silent policy process)
      world calls between scoops (pipe) <-----------------> MuJoCo world steps here (sim)

The servo never waits on the policy side: segments, state and snapshots cross through seqlock
channels in shared memory (``imrl_ctrl.shm``), the newest wins. The policy side plans from the
state its committed segment has at the switch time (exact: a segment is a table); a segment that
arrives after its switch time is refused by the servo, which keeps following the committed one
into its certified stop. The policy side silent (hung, or dead) for ``stop_after_s`` stops the
robot from the servo side.
"""

from __future__ import annotations

import gc
import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.backends.base import Backend
from imrl_ctrl.clock import MonotonicClock
from imrl_ctrl.config import ExecutorConfig
from imrl_ctrl.executor import Lifecycle, SegmentResult, State, StepError, guarded
from imrl_ctrl.rate import RateLoop
from imrl_ctrl.servo_process import SEGMENT_META, STATE_META, Channels, ServoSpec, servo_main
from imrl_ctrl.shm import Channel, SharedFloats
from imrl_ctrl.telemetry import Telemetry
from imrl_ctrl.types import JointTarget, ObservationSource, Policy
from safety.pipeline import Pipeline, Plan
from safety.segment import ROW_WIDTH, Segment

FloatArray = NDArray[np.float64]

#: segment rows the channel holds at most (horizon + the longest stop + the baseline's settling)
MAX_SEGMENT_ROWS = 4096
#: how long the planner waits for the servo to take or refuse the segment sent last [s]
SEEN_TIMEOUT_S = 0.02
#: how long start() waits for the servo process to report ready [s]
STARTUP_TIMEOUT_S = 20.0
#: a segment takes over at least this many times the slowest of the last LEAD_WINDOW plans after
#: its planning began (and at least ``switch_lead_s``), but never later than MAX_SWITCH_LEAD_S [s]:
#: with a fixed 40 ms lead, planning on a loaded machine (60-100 ms) delivered every segment after
#: its switch time, the servo refused them all, and the arm held still for whole scoops
LEAD_PLAN_FACTOR = 1.5
LEAD_WINDOW = 10
MAX_SWITCH_LEAD_S = 0.25
#: this many segments in a row refused by the servo (or never taken) fault the run
REFUSED_FAULT_COUNT = 20


class WorldUnavailableError(RuntimeError):
    """The simulated world cannot be reached: the servo process that steps it is gone."""


#: the policy side stops waiting on the servo's pipe this long before its tick (then sleeps precisely) [s]
SERVO_WAKE_MARGIN_S = 0.001


class PlanRecord(NamedTuple):
    """One plan of the policy loop: times [s], the decisive verdict's outcome, and how many
    configurations certification checked."""

    t: float  # the executor clock when planning started
    wall_s: float  # the whole plan (validation, level IK, timing, certification)
    outcome: str  # accepted, modified, rejected ("" when the verdict has none)
    validate_s: float
    level_ik_s: float
    timing_s: float
    certify_s: float
    path_checks: int  # configurations certification checked: boxes over the setpoints between checkpoints
    stop_checks: int  # the stops from the checkpoints
    fine_checks: int  # tick by tick, where a checkpoint's part failed

    @property
    def samples(self) -> int:
        """Configurations certification checked, all parts."""
        return self.path_checks + self.stop_checks + self.fine_checks


class RealtimeExecutor(Lifecycle):
    """Same interface as ``Executor`` (start, run_until, new_segment, stop). ``backend`` is read once
    here for the start pose; ``make_backend`` (picklable) builds the one the servo process drives.
    ``world``: the simulated world (its copy here is the mirror the policy side renders from; the
    servo process steps its own, rebuilt by ``make_backend``), or None for a real robot.
    ``decode_snapshot(t, payload)`` turns the servo's snapshot into what ``observer.observe`` takes."""

    def __init__(
        self,
        backend: Backend,
        make_backend: Callable[[], tuple[Backend, Any]],
        world: Any,
        policy: Policy,
        observer: ObservationSource,
        pipeline: Pipeline,
        config: ExecutorConfig,
        telemetry: Telemetry,
        decode_snapshot: Callable[[float, FloatArray], Any],
        *,
        snapshot_size: int,
        max_duration_s: float = 600.0,
    ) -> None:
        super().__init__(policy, observer, pipeline, telemetry)
        self.backend, self.make_backend, self.world, self.cfg = backend, make_backend, world, config
        self.servo_period_s = 1.0 / config.servo_hz
        self.policy_period_s = 1.0 / config.policy_hz
        self.decode_snapshot = decode_snapshot
        self.clock = MonotonicClock(offset=float(world.time) if world is not None else 0.0)
        self.ch = Channels(
            segments=Channel(SEGMENT_META, MAX_SEGMENT_ROWS * ROW_WIDTH),
            state=Channel(STATE_META, 12),
            snapshot=Channel(1, max(snapshot_size, 1)),
            heartbeat=SharedFloats(2),
        )
        self._channels_open = True
        self._max_ticks = int(max_duration_s * config.servo_hz)
        self._proc: Any = None
        self._conn: Any = None
        self.loop: RateLoop | None = None
        self.servo_report: dict[str, Any] = {}
        self.servo_stats: dict[str, Any] = {}
        self.render_s: list[float] = []
        self.plan_s: list[float] = []
        self.level_ik_s: list[float] = []
        #: one record per plan: when, its wall time, its outcome and the layer's stages in it
        #: (imrl-profile's timeline and plans.csv)
        self.plan_log: list[PlanRecord] = []
        self.segments_sent: dict[int, tuple[float, float, float]] = {}  # id -> (t_obs, t_sent, switch_t)
        self._sent: Segment | None = None
        self._snap: Any = None
        self._servo_fault: str | None = None
        self._gc_frozen = False
        self.warm_up_s = 0.0
        self.refused_in_row = 0
        self.switch_lead_max_s = 0.0  # the longest switch lead used (adapted to planning times)

    def now(self) -> float:
        return self.clock.now()

    # --- the servo process -------------------------------------------------------------------
    def _send(self, *msg: Any) -> None:
        if self._conn is not None and self._proc is not None and self._proc.is_alive():
            try:
                self._conn.send(msg)
            except (BrokenPipeError, OSError):
                return  # the servo process is gone: _poll reports it
            self.ch.heartbeat.values[1] += 1.0  # tells the servo there is something on the pipe

    def _stop_robot(self, reason: str) -> None:
        self._send("stop", reason)

    def _poll(self) -> str | None:
        """Messages from the servo process; the fault reason when it faulted or died."""
        conn = self._conn
        try:
            while conn.poll():
                kind, *rest = conn.recv()
                if kind == "fault" and self._servo_fault is None:
                    self._servo_fault = "servo: " + rest[0]
                elif kind == "telemetry":
                    self._take_telemetry(*rest)
        except (EOFError, OSError):
            pass
        if self._servo_fault is not None:
            return self._servo_fault
        if not self._proc.is_alive():
            self._servo_fault = f"the servo process died (exit code {self._proc.exitcode})"
            return self._servo_fault
        return None

    def call(self, name: str, *args: Any) -> Any:
        """Call the simulated world in the servo process (between scoops); keeps the heartbeat."""
        if self._proc is None or not self._proc.is_alive():
            raise WorldUnavailableError(f"cannot call {name}: the servo process is not running")
        self._send("call", name, args)
        while True:
            self._beat()
            if self._conn.poll(0.05):
                kind, *rest = self._conn.recv()
                if kind == "result":
                    return rest[0]
                if kind == "error":
                    raise RuntimeError(f"world call {name} failed in the servo process: {rest[0]}")
                if kind == "fault" and self._servo_fault is None:
                    self._servo_fault = "servo: " + rest[0]
            elif not self._proc.is_alive():
                code = self._proc.exitcode
                raise WorldUnavailableError(f"cannot call {name}: the servo process died (exit code {code})")

    def _beat(self) -> None:
        self.ch.heartbeat.values[0] = self.clock.now()

    def start(self) -> None:
        begun = self._begin(self.backend)
        if begun is None:  # nothing started: the servo process never runs
            return
        st, now = begun
        cpu = self.cfg.servo_cpu
        n_cpu = os.cpu_count() or 1
        spec = ServoSpec(
            make_backend=self.make_backend,
            limits=self.pipeline.limits,
            dt=self.servo_period_s,
            offset=self.clock._offset,
            q0=np.asarray(st.q, dtype=np.float64),
            stop_after_s=self.pipeline.watchdog.stop_after_s,
            late_fault_count=self.pipeline.watchdog.late_tick_fault_count,
            tracking_fault_rad=self.pipeline.watchdog.tracking_fault_rad,
            max_ticks=self._max_ticks,
            snapshot_every=max(1, round(self.cfg.servo_hz / self.cfg.snapshot_hz)),
            cpu=None if cpu is None else cpu % n_cpu,
            fifo_priority=self.cfg.servo_fifo_priority,
            spin_s=self.cfg.servo_spin_s,
            parent_pid=os.getpid(),
        )
        try:
            self._warm_up()
        except Exception as err:  # the policy cannot act at all here: fault before the servo starts
            self._fault(f"policy raised {type(err).__name__} in its warm-up: {err}")
            return
        # what exists now (models, imported libraries, a test session's history: a million objects
        # and more) is frozen out of the collector's walks until the run ends: a full collection of
        # it stalled this side for over a second, the policy watchdog's stop time
        gc.collect()
        gc.freeze()
        self._gc_frozen = True
        self._beat()
        # spawn, not fork: a fork inherits locks that other threads (renderers, torch, tqdm) hold
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._conn = parent
        self._proc = ctx.Process(target=servo_main, args=(spec, self.ch, child), name="imrl-servo", daemon=True)
        self._proc.start()
        child.close()
        try:
            if not parent.poll(STARTUP_TIMEOUT_S):
                raise EOFError(f"it did not report ready within {STARTUP_TIMEOUT_S} s")
            kind, report, *clock = parent.recv()
        except (EOFError, OSError) as err:
            kind, report, clock = "error", f"the servo process did not start: {err or 'it exited'}", []
        if kind != "ready":
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.kill()
            self._proc = None
            self._fault(str(report))
            return
        self.servo_report = report
        self.clock = MonotonicClock(epoch=clock[0], offset=clock[1])  # the servo's clock, from now on
        if spec.cpu is not None and n_cpu > 1 and hasattr(os, "sched_setaffinity"):
            try:  # the policy side keeps off the servo's CPU
                os.sched_setaffinity(0, set(range(n_cpu)) - {spec.cpu})
                self.servo_report["policy_affinity"] = sorted(set(range(n_cpu)) - {spec.cpu})
            except OSError as err:
                self.servo_report["policy_affinity_error"] = err.strerror
        self.loop = RateLoop(self.clock, self.policy_period_s, t0=self.clock.now())
        self.pipeline.watchdog.reset(self.clock.now())  # starting the servo process took a while
        self.telemetry.event(now, "state", state=self.state.value)
        self.telemetry.event(now, "servo_process", **self.servo_report)

    def _warm_up(self) -> None:
        """One observation and act() before the clock starts: the first render creates the renderer
        and the first inference initializes the model, which can take a second (then a stale target
        and a silence hold). The policy is reset before each scoop (``new_segment``)."""
        if self.world is None:  # a robot: the measured state, and the cameras when the policy sees
            if not self.policy.needs_frames:
                return
            st = self.backend.read_state()
            snap = self.decode_snapshot(float(st.t), np.concatenate([st.q, st.dq]))
        else:
            d = self.world.data
            active = self.world.active.astype(np.float64)
            snap = self.decode_snapshot(float(d.time), np.concatenate([d.qpos, d.qvel, active]))
        t0 = time.perf_counter()
        self.policy.act(self.observer.observe(snap))
        self.observer.reset()
        self.warm_up_s = time.perf_counter() - t0

    def new_segment(self, seed: int | None = None) -> None:
        self._beat()
        super().new_segment(seed)
        self._send("new_segment")
        self.pipeline.watchdog.reset(self.clock.now())  # the new scoop's policy gets the full grace time
        self._beat()

    def stop(self) -> None:
        """Normal end (a FAULTED executor stays FAULTED): the robot stopped, the servo process
        finished, its telemetry collected."""
        if self.state is State.RUNNING:
            self.state = State.STOPPING
        self._send("stop", "executor stopped")
        self._finish()
        if self.state is State.STOPPING:
            self.state = State.STOPPED
            self.telemetry.event(self.clock.now(), "state", state=self.state.value)

    def _finish(self) -> None:
        if self._gc_frozen:  # the run is over: what it left behind may be collected again
            gc.unfreeze()
            self._gc_frozen = False
        proc = self._proc
        if proc is None:
            self._close_channels()
            return
        self._send("finish")
        deadline = time.monotonic() + 10.0
        while proc.is_alive() and time.monotonic() < deadline and not self.servo_stats:
            try:
                if self._conn.poll(0.1):
                    kind, *rest = self._conn.recv()
                    if kind == "telemetry":
                        self._take_telemetry(*rest)
            except (EOFError, OSError):
                break
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.kill()
        self._proc = None
        self._close_channels()

    def _close_channels(self) -> None:
        if self._channels_open:
            self._channels_open = False
            for c in (self.ch.segments, self.ch.state, self.ch.snapshot, self.ch.heartbeat):
                c.close(unlink=True)

    def _take_telemetry(self, scalars: FloatArray, vectors: FloatArray, stats: dict[str, Any]) -> None:
        self.telemetry.extend(scalars, vectors)
        self.servo_stats = stats

    # --- the policy loop ---------------------------------------------------------------------
    def _resolve_sent(self) -> None:
        """Before planning the next segment: wait (a servo tick or two) until the servo has taken or
        refused the one sent last, and tell the planner, so that it plans from what the servo follows."""
        sent = self._sent
        if sent is None:
            return
        deadline = time.perf_counter() + SEEN_TIMEOUT_S
        while True:
            msg = self.ch.state.read(new_only=False)
            if msg is not None and int(msg[0][3]) == sent.id:
                taken = bool(msg[0][4])
                break
            if time.perf_counter() > deadline:  # never seen: the servo is stalled (its watchdogs will say)
                taken = False
                break
            time.sleep(0.0002)
        self.pipeline.committed_to(sent, taken)
        self.refused_in_row = 0 if taken else self.refused_in_row + 1
        self._sent = None
        if self.refused_in_row >= REFUSED_FAULT_COUNT:
            slowest = max(self.plan_s[-REFUSED_FAULT_COUNT:], default=0.0)
            raise StepError(
                f"the servo refused {self.refused_in_row} segments in a row (the arm held still): each came "
                f"after its switch time; planning took up to {slowest * 1e3:.0f} ms against a lead of "
                f"{self._lead() * 1e3:.0f} ms (at most {MAX_SWITCH_LEAD_S * 1e3:.0f} ms): the machine is too loaded"
            )

    def _lead(self) -> float:
        """How long after planning starts its segment takes over [s]: the configured lead, or more when
        the last plans were slow (so that a segment arrives before it is due)."""
        need = LEAD_PLAN_FACTOR * max(self.plan_s[-LEAD_WINDOW:], default=0.0)
        return min(max(self.cfg.switch_lead_s, need), MAX_SWITCH_LEAD_S)

    def _switch_time(self, now: float) -> float:
        """The first servo tick at least the lead (``_lead``) from now, on the servo's tick grid."""
        msg = self.ch.state.read(new_only=False)
        t_tick = float(msg[0][0]) if msg is not None else now
        dt = self.servo_period_s
        lead = self._lead()
        self.switch_lead_max_s = max(self.switch_lead_max_s, lead)
        return t_tick + math.ceil((now + lead - t_tick) / dt - 1e-9) * dt

    def _policy_step(self, now: float) -> None:
        if self.world is None:  # a robot: observe its measured state, as the servo last read it
            st = self.ch.state.read(new_only=False)
            if st is not None:
                self._snap = self.decode_snapshot(float(st[0][0]), st[1])
        else:
            snap = self.ch.snapshot.read()
            if snap is not None:
                self._snap = self.decode_snapshot(float(snap[0][0]), snap[1])
        if self._snap is None:
            return
        t0 = time.perf_counter()
        obs = guarded("observation", lambda: self.observer.observe(self._snap))
        t1 = time.perf_counter()
        target = guarded("policy", lambda: self.policy.act(obs))  # type: ignore[arg-type]
        t2 = time.perf_counter()
        self.render_s.append(t1 - t0)
        self.inference_s.append(t2 - t1)
        self.policy_steps += 1
        if target is None:
            return
        if not isinstance(target, JointTarget):
            raise StepError(f"policy returned {type(target).__name__}, not a JointTarget or None")
        self._last_target = target
        self._resolve_sent()
        t_plan = self.clock.now()
        switch = self._switch_time(t_plan)
        plan: Plan = guarded("planning", lambda: self.pipeline.plan(target.q, target.t_obs, t_plan, switch))  # type: ignore[assignment]
        t3 = time.perf_counter()
        tm = self.pipeline.times
        self.plan_s.append(t3 - t2)
        if tm.level_ik > 0.0:
            self.level_ik_s.append(tm.level_ik)
        outcome = plan.verdict.outcome.value if plan.verdict.outcome is not None else ""
        self.plan_log.append(PlanRecord(t_plan, t3 - t2, outcome, tm.validate, tm.level_ik, tm.timing, tm.certify,
                                        tm.path_checks, tm.stop_checks, tm.fine_checks))  # fmt: skip
        tm.clear()
        self._record_plan(t_plan, plan)
        seg = plan.segment
        if seg is not None:
            self.ch.segments.write((seg.id, seg.t0, seg.rows, target.t_obs, seg.base_id), seg.to_array())
            self.segments_sent[seg.id] = (target.t_obs, self.clock.now(), seg.t0)
            self._sent = seg

    def run_until(self, done: Callable[[JointTarget | None], bool], timeout_s: float) -> SegmentResult:
        """Run the policy loop until ``done(last_target)``, ``timeout_s`` passes, or a fault."""
        if self.state is not State.RUNNING or self.loop is None:
            raise RuntimeError(f"executor is {self.state.value}, not RUNNING: call start() first")
        t_end = self.clock.now() + timeout_s
        while True:
            # between ticks, wait on the servo's pipe: a fault it reports ends the run at once,
            # not at the next policy tick (up to a policy period later)
            reason = self._wait_for_servo(self.loop.next_deadline())
            if reason is not None and (end := self._ended(reason, done, self.clock.now(), t_end)) is not None:
                return end
            tick = self.loop.wait()
            now = tick.actual
            self._beat()
            reason = self._poll()
            if reason is None:
                reason = self._silence(now)
            if reason is None:
                try:
                    self._policy_step(now)
                except StepError as err:
                    reason = str(err)
            if (end := self._ended(reason, done, now, t_end)) is not None:
                return end

    def _wait_for_servo(self, until: float) -> str | None:
        """Sleep until ``until`` (clock time) or a fault from the servo process, whichever is first;
        the fault reason or None. Other messages (telemetry) are taken as they come."""
        while (left := until - self.clock.now() - SERVO_WAKE_MARGIN_S) > 0:
            try:
                if not self._conn.poll(left):
                    return None
            except (EOFError, OSError):
                return None  # the pipe is gone: _poll at the tick reports the dead process
            reason = self._poll()
            if reason is not None:
                return reason
        return None

    def _silence(self, now: float) -> str | None:
        """The policy silence watchdog: holding is the committed segment's own stop; stop faults."""
        stop, v = self.pipeline.silence(now)
        if v is not None:
            self._intervention(now, v)
        return v.reason if stop and v is not None else None

    # --- what the run measured ---------------------------------------------------------------
    def reaction_s(self) -> FloatArray:
        """Per committed segment: from its observation's time to the first servo setpoint of it [s]."""
        seg = self.telemetry.column("segment")
        t = self.telemetry.column("t_scheduled")
        if seg.size == 0:
            return np.zeros(0)
        first = np.flatnonzero(np.diff(np.concatenate([[-1.0], seg])) != 0)
        out = [t[i] - self.segments_sent[int(seg[i])][0] for i in first if int(seg[i]) in self.segments_sent]
        return np.array(out)
