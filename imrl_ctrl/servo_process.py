"""The servo loop in its own process (realtime runs): nothing slow shares its interpreter.

It owns the backend (in simulation the MuJoCo world steps here), and every servo period it:
reads the newest committed segment from shared memory (if any), samples it at the tick's
scheduled time, runs the last-line check (finite, limits, continuity), commands the backend,
reads the robot's state, runs the watchdogs (backend fault or protective stop, missed deadlines,
a silent or dead policy process) and publishes the state (every tick) and a snapshot of the whole
simulation state (every ``snapshot_every`` ticks, for the policy side's mirrored rendering).
A fault stops the robot and is reported; the loop goes on holding until told to finish, then
sends its telemetry back. gc is frozen and disabled in the loop; CPU affinity and SCHED_FIFO are
asked for and reported, never required.

What crosses: segments in (``Channel``), robot state and snapshots out (``Channel``), the heartbeat
time and a count of messages sent in (``SharedFloats``), and rare commands and their replies over a
pipe (read only when the count changed) (stop, finish, and
calls into the simulated world between scoops: scoring reads, taking eaten food out).
"""

from __future__ import annotations

import gc
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.backends.base import Backend, BackendError
from imrl_ctrl.clock import Clock, MonotonicClock, RealtimeSimClock
from imrl_ctrl.rate import RateLoop
from imrl_ctrl.shm import Channel, SharedFloats
from imrl_ctrl.telemetry import SCALARS, VECTORS
from imrl_ctrl.types import Setpoint
from safety.limits import JointLimits
from safety.segment import ROW_WIDTH, Segment, SegmentFollower
from safety.watchdog import tracking_fault

FloatArray = NDArray[np.float64]

#: state channel meta: t, k, active segment, last offered segment, offer accepted, faulted, physics s,
#: ticks, the latest accepted segment (pending or active: what the next one must be planned from)
STATE_META = 9
SEGMENT_META = 5  # id, t0, rows, t_obs, base id
#: world calls the policy side may make (between scoops)
WORLD_CALLS = frozenset(
    {"particle_positions", "particle_velocities", "dish_pose", "remove_particles", "contact_reset", "contact_stats"}
)


@dataclass
class ServoSpec:
    """What the servo process needs (pickled to a spawned process: it inherits nothing)."""

    #: builds the backend in the servo process, with the simulated world it steps (None on a robot)
    make_backend: Callable[[], tuple[Backend, Any]]
    limits: JointLimits
    dt: float
    offset: float  # the executor clock's reading at its start, without a simulated world [s]
    q0: FloatArray
    stop_after_s: float  # the policy side silent this long: stop and fault
    late_fault_count: int
    max_ticks: int
    snapshot_every: int
    cpu: int | None
    fifo_priority: int
    spin_s: float = 0.0003  # the clock sleeps, then busy-waits the last spin_s before each deadline
    #: a measured joint this far from the previous tick's setpoint faults the run [rad]
    tracking_fault_rad: float = math.inf
    parent_pid: int = field(default_factory=os.getppid)


@dataclass
class Channels:
    segments: Channel  # policy side -> servo: packed Segment rows
    state: Channel  # servo -> policy side: robot state every tick
    snapshot: Channel  # servo -> policy side: qpos, qvel, active particles
    heartbeat: SharedFloats  # policy side -> servo: [its clock time each loop, messages sent on the pipe]


def realtime_setup(cpu: int | None, fifo_priority: int) -> dict[str, Any]:
    """Freeze and disable gc; ask for CPU affinity and SCHED_FIFO. Says what was granted."""
    gc.collect()
    gc.freeze()
    gc.disable()
    report: dict[str, Any] = {"gc": "frozen and disabled", "affinity": None, "sched_fifo": False}
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {cpu})
            report["affinity"] = [cpu]
        except OSError as err:
            report["affinity_error"] = err.strerror
    report.update(ask_fifo(fifo_priority))
    if report["sched_fifo"]:
        report["fifo_helper_threads"] = _helper_threads_fifo(fifo_priority - 1)
    return report


def _helper_threads_fifo(priority: int) -> int:
    """SCHED_FIFO at ``priority`` for the process's other threads (the backend's own: ur_rtde
    receives the robot's state in a thread it started): a state the loop waits for must not wait
    behind rendering or planning. How many were granted."""
    me = threading.get_native_id()
    granted = 0
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return 0
    for tid in tids:
        if tid == me or priority <= 0:
            continue
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            granted += 1
        except OSError:
            continue  # a thread that ended meanwhile, or no permission: the count says so
    return granted


def ask_fifo(priority: int) -> dict[str, Any]:
    """Ask SCHED_FIFO at ``priority`` for the calling thread (0: do not ask); says what was granted."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return {"sched_fifo": False}
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as err:
        return {"sched_fifo": False, "sched_fifo_error": err.strerror}
    return {"sched_fifo": True, "fifo_priority": priority}


class _Servo:
    def __init__(self, spec: ServoSpec, ch: Channels, conn: Connection) -> None:
        self.spec, self.ch, self.conn = spec, ch, conn
        self.backend, self.world = spec.make_backend()
        w = self.world
        #: the executor's clock: zero (plus the world's time) when the loop is about to start, so the
        #: physics has nothing to catch up; the policy side adopts it from the ready message
        self.epoch, self.offset = time.monotonic(), float(w.time) if w is not None else spec.offset
        self.clock: Clock = MonotonicClock(epoch=self.epoch, offset=self.offset)
        self.follower = SegmentFollower(spec.limits, spec.dt)
        self.fault = ""
        self.stopped = False
        self.loaded = False
        self.last_offer = (0.0, 0.0)
        self.scalars = np.zeros((spec.max_ticks, len(SCALARS)))
        self.vectors = np.zeros((spec.max_ticks, len(VECTORS), 6))
        self.n = 0
        self.dropped = 0
        self.counters = {
            "backend_faults": 0, "protective_stops": 0, "late_tick_faults": 0, "policy_silent": 0, "tracking_faults": 0
        }  # fmt: skip

    def _stop(self, reason: str) -> None:
        if not self.fault:
            self.fault = reason
            self.conn.send(("fault", reason))
        self.backend.stop(reason)

    def _call(self, name: str, args: tuple[Any, ...]) -> Any:
        w = self.world
        if w is None or name not in WORLD_CALLS:
            raise ValueError(f"no world call {name!r} on this backend")
        if name == "contact_reset":
            return w.contact_log.reset()
        if name == "contact_stats":
            return float(w.contact_log.max_spoon_bowl_force_n), bool(w.contact_log.arm_contact)
        return getattr(w, name)(*args)

    def _commands(self) -> bool:
        """Handle what the policy side sent; False once told to finish."""
        while self.conn.poll():
            msg = self.conn.recv()
            kind = msg[0]
            if kind == "finish":
                return False
            if kind == "stop":
                self.stopped = True
                self.backend.stop(msg[1])
            elif kind == "new_segment":
                self.loaded = False
            elif kind == "call":
                try:
                    self.conn.send(("result", self._call(msg[1], msg[2])))
                except Exception as err:  # a bad call is the caller's error, never the servo's
                    self.conn.send(("error", f"{type(err).__name__}: {err}"))
        return True

    def run(self) -> None:
        spec, ch = self.spec, self.ch
        dt = spec.dt
        t0 = self.clock.now()
        loop = RateLoop(self.clock, dt, t0=t0)
        backend = self.backend
        w = self.world
        late_n = spec.late_fault_count
        hb = ch.heartbeat.values
        last_hb = t0
        msgs_seen = 0.0
        physics0 = 0.0
        prev_q = np.asarray(spec.q0, dtype=np.float64)  # the setpoint the robot tracks when a tick reads it
        while True:
            tw = time.perf_counter()
            tick = loop.wait()
            c0 = time.perf_counter()
            now = tick.scheduled
            msg = ch.segments.read()
            if msg is not None:
                meta, rows = msg
                rows = rows.reshape(-1, ROW_WIDTH)
                seg = Segment.from_array(int(meta[0]), float(meta[1]), dt, rows, float(meta[3]), int(meta[4]))
                ok = self.follower.offer(seg, now)
                self.last_offer = (float(seg.id), 1.0 if ok else 0.0)
            smp = self.follower.sample(now)
            if smp.check and not self.fault:
                self._stop(f"last-line check: {smp.check}")
            self.loaded = self.loaded or smp.dips
            st = None
            b0 = time.perf_counter()
            try:
                if not (self.fault or self.stopped):
                    backend.command(Setpoint(now, smp.q, smp.dq, smp.ddq))
                st = backend.read_state()
            except BackendError as err:
                self.counters["backend_faults"] += 1
                self._stop(f"backend error: {err}")
            if st is not None and not self.fault:
                if st.fault is not None and not self.stopped:
                    self.counters["backend_faults"] += 1
                    self._stop(f"backend error: {st.fault}")
                elif st.protective_stop:
                    self.counters["protective_stops"] += 1
                    self._stop("protective stop")
                elif not self.stopped and (off := tracking_fault(st.q, prev_q, spec.tracking_fault_rad)):
                    self.counters["tracking_faults"] += 1
                    self._stop(off)
            prev_q = smp.q
            b1 = time.perf_counter()
            physics = getattr(self.clock, "last_physics_s", 0.0)
            if loop.consecutive_late >= late_n and not self.fault:
                self.counters["late_tick_faults"] += 1
                self._stop(self._late_reason(loop.consecutive_late, physics))
            last_hb = max(last_hb, float(hb[0]))  # the loop's start counts as the first beat
            if tick.actual - last_hb > spec.stop_after_s and not self.fault:
                self.counters["policy_silent"] += 1
                quiet = tick.actual - last_hb
                self._stop(f"the policy process has been silent for {quiet:.2f} s (stop after {spec.stop_after_s} s)")
            if os.getppid() != spec.parent_pid:  # the policy process died: stop and go
                backend.stop("the policy process died")
                return
            q = np.asarray(st.q) if st is not None else smp.q
            dq = np.asarray(st.dq) if st is not None else np.zeros(6)
            physics0 += physics
            fault = 1.0 if self.fault else 0.0
            latest = self.follower.latest_id
            state_meta = (now, tick.k, smp.segment_id, *self.last_offer, fault, physics0, loop.ticks, latest)
            ch.state.write(state_meta, np.concatenate([q, dq]))
            if w is not None and tick.k % spec.snapshot_every == 0:
                d = w.data
                ch.snapshot.write((float(d.time),), np.concatenate([d.qpos, d.qvel, w.active.astype(np.float64)]))
            if hb[1] != msgs_seen:  # the pipe is only polled when the policy side has sent something
                msgs_seen = hb[1]
                if not self._commands():
                    break
            c1 = time.perf_counter()
            if self.n < spec.max_ticks:
                self.scalars[self.n] = (
                    tick.scheduled, tick.actual, tick.lateness, 0.0, c1 - c0 - (b1 - b0), b1 - b0, c0 - tw,
                    0.0, 0.0, 0.0, 0.0, 0.0, smp.mode, float(self.loaded), physics, smp.segment_id,
                )  # fmt: skip
                v = self.vectors[self.n]
                v[0], v[1], v[2], v[3], v[4], v[5] = smp.q, smp.q, smp.dq, smp.ddq, q, dq
                self.n += 1
            else:
                self.dropped += 1
        self.conn.send(
            (
                "telemetry",
                self.scalars[: self.n].copy(),
                self.vectors[: self.n].copy(),
                {"missed": loop.missed, "late_ticks": loop.late_ticks, "ticks": loop.ticks, "dropped": self.dropped,
                 "refused_segments": self.follower.refused, "physics_s": physics0, "wall_s": self.clock.now() - t0,
                 "sim_s": float(w.time) if w is not None else math.nan, **self.counters},
            )
        )  # fmt: skip

    def prepare(self) -> None:
        """Touch what the loop touches, then start the clock (at the world's time: nothing to catch up)."""
        self.follower.reset(Segment.rest(self.spec.q0, self.offset, self.spec.dt))
        self._warm(self.offset)
        w = self.world
        self.epoch = time.monotonic()
        self.clock = (
            RealtimeSimClock(w, epoch=self.epoch, spin_s=self.spec.spin_s)
            if w is not None
            else MonotonicClock(spin_s=self.spec.spin_s, epoch=self.epoch, offset=self.offset)
        )
        self.follower.reset(Segment.rest(self.spec.q0, self.clock.now(), self.spec.dt))

    def _warm(self, t0: float, n: int = 300) -> None:
        """Run the tick's reads and writes (nothing commanded) before the clock starts: a forked
        process pays a copy-on-write page fault the first time it touches each page it shares with
        its parent, which made the first few hundred real ticks up to 10x slower."""
        ch = self.ch
        w = self.world
        self.scalars[:] = 0.0  # touch the telemetry buffers first (100+ ms for 10 minutes of them): the
        self.vectors[:] = 0.0  # last reads below then come just before the loop (a robot's watchdog)
        for _ in range(n):
            smp = self.follower.sample(t0)
            st = self.backend.read_state()
            ch.state.write(
                (t0, 0, smp.segment_id, 0, 0, 0, 0, 0, self.follower.latest_id), np.concatenate([st.q, st.dq])
            )
            if w is not None:
                d = w.data
                ch.snapshot.write((float(d.time),), np.concatenate([d.qpos, d.qvel, w.active.astype(np.float64)]))

    def _late_reason(self, n: int, physics_s: float) -> str:
        dt_ms = self.spec.dt * 1e3
        if physics_s > 0.8 * self.spec.dt:
            return (
                f"{n} late servo ticks in a row: the physics cannot keep up with the wall clock "
                f"(its last step took {physics_s * 1e3:.2f} ms for a {dt_ms:.1f} ms period), not the control"
            )
        return f"{n} late servo ticks in a row (a deadline missed by over half a {dt_ms:.1f} ms period)"


def servo_main(spec: ServoSpec, ch: Channels, conn: Connection) -> None:
    """Entry point of the servo process (spawned)."""
    try:
        servo = _Servo(spec, ch, conn)
    except Exception as err:  # the backend could not be built: say so, the policy side faults
        conn.send(("error", f"the servo process could not start its backend: {type(err).__name__}: {err}"))
        conn.close()
        return
    report = realtime_setup(spec.cpu, spec.fifo_priority)
    servo.prepare()
    with servo.backend:
        conn.send(("ready", report, servo.epoch, servo.offset))
        try:
            servo.run()
        except BaseException as err:  # whatever kills the loop stops the robot first, then is reported
            servo.backend.stop(f"servo process failed: {err}")
            conn.send(("fault", f"servo process raised {type(err).__name__}: {err}"))
            raise
        finally:
            servo.backend.stop("servo process finished")
            conn.close()
