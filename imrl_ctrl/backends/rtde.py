"""A UR robot over RTDE with the real ``ur_rtde`` 1.6.5 client: ``RTDEControlInterface`` (servoJ,
stops, the robot-side watchdog), ``RTDEReceiveInterface`` (the state) and ``DashboardClient``
(recovery). Our own ``RateLoop`` paces the stream: ``command()`` sends one servoJ per tick with the
servo period, the lookahead and the gain of the config.

Faults are ``BackendError`` with a reason that names them: a protective stop, an emergency stop,
the control script no longer running, a lost connection, ``servoJ`` returning False. ``stop()`` is
servoStop then stopJ, idempotent; leaving the context never leaves a servo stream running. The
robot-side watchdog (``setWatchdog``, a blocking round trip) is armed at the first state read,
before any servo deadline, and fed by every servoJ (``kickWatchdog`` before the stream and once
stopped), so the robot stops by itself when this process dies or hangs.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from functools import partial
from types import TracebackType
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.backends.base import BackendError
from imrl_ctrl.config import RtdeConfig
from imrl_ctrl.types import JOINT_NAMES, BackendInfo, RobotState, Setpoint, frozen_array

FloatArray = NDArray[np.float64]

ROBOT_MODE_RUNNING = 7
SAFETY_MODE_NORMAL, SAFETY_MODE_REDUCED = 1, 2
SAFETY_BIT_PROTECTIVE, SAFETY_BIT_EMERGENCY = 1 << 2, 1 << 7
SAFETY_BIT_ROBOT_ESTOP, SAFETY_BIT_SYSTEM_ESTOP = 1 << 6, 1 << 5
RUNTIME_PLAYING = 2
#: ur_rtde clients whose link died, kept alive until the process ends
_DEAD_CLIENTS: list[Any] = []
#: deceleration of servoStop and stopJ when stopping [rad/s^2]
STOP_DECELERATION = 4.0


@dataclass(frozen=True)
class UrStatus:
    """What the receive interface reports besides the joints."""

    timestamp: float
    robot_mode: int
    safety_mode: int
    safety_status_bits: int
    runtime_state: int
    speed_scaling: float

    def fault(self) -> str | None:
        """The reason the robot cannot be commanded, or None."""
        bits = self.safety_status_bits
        if bits & (SAFETY_BIT_EMERGENCY | SAFETY_BIT_ROBOT_ESTOP | SAFETY_BIT_SYSTEM_ESTOP):
            return f"emergency stop (safety mode {self.safety_mode})"
        if bits & SAFETY_BIT_PROTECTIVE:
            return None  # reported as protective_stop
        if self.safety_mode not in (SAFETY_MODE_NORMAL, SAFETY_MODE_REDUCED):
            return f"safety mode {self.safety_mode} (not normal)"
        if self.robot_mode != ROBOT_MODE_RUNNING:
            return f"robot mode {self.robot_mode} (not running)"
        if self.runtime_state != RUNTIME_PLAYING:
            return f"the control script is not running (runtime state {self.runtime_state})"
        return None


class RtdeBackend:
    """The ``Backend`` of a UR over RTDE (see the module docstring). ``connect()`` (done by
    ``open_rtde_backend``) opens the three clients and checks the robot and its start pose."""

    def __init__(self, cfg: RtdeConfig, start_q: FloatArray | None = None) -> None:
        self.cfg = cfg
        self.info = BackendInfo("ur_rtde", 6, JOINT_NAMES, 1.0 / cfg.servo_hz)
        self.start_q = None if start_q is None else np.asarray(start_q, dtype=np.float64)
        self.rtde_c: Any = None
        self.rtde_r: Any = None
        self.dashboard: Any = None
        self.streaming = False
        self.stopped_reason: str | None = None
        self.connect_s = 0.0
        self.commands = 0
        self.watchdog_armed = False
        self._last_ts = -1.0
        self._last_change = 0.0
        #: the link died: ur_rtde's objects are not touched again (calls on them crashed it)
        self.link_lost = False

    # --- connection ------------------------------------------------------------------------------
    def connect(self) -> None:
        import dashboard_client
        import rtde_control
        import rtde_receive

        host, freq = self.cfg.host, float(self.cfg.servo_hz)
        t0 = time.perf_counter()
        try:
            self.rtde_r = rtde_receive.RTDEReceiveInterface(host, freq)
            self.rtde_c = rtde_control.RTDEControlInterface(host, freq)
            self.dashboard = dashboard_client.DashboardClient(host)
            self.dashboard.connect()
        except RuntimeError as err:
            self.close()
            raise BackendError(f"cannot connect to the UR controller at {host}: {err}") from None
        self.connect_s = time.perf_counter() - t0
        why = self._wait_ready(self.cfg.ready_timeout_s, kick=False)
        if why is not None:
            self.close()
            raise BackendError(f"the robot at {host} is not ready: {why}")
        if self.start_q is not None:
            q = np.array(self.rtde_r.getActualQ(), dtype=np.float64)
            far = float(np.max(np.abs(q - self.start_q)))
            if far > self.cfg.start_tolerance_rad:
                self.close()
                raise BackendError(
                    f"the robot is {far:.3f} rad from the start pose (tolerance {self.cfg.start_tolerance_rad} rad): "
                    "move it there first (imrl-run --move-home)"
                )

    def _arm_watchdog(self) -> None:
        """setWatchdog blocks for a round trip (up to tens of ms): done at the first state read (the
        servo process reads before its clock starts), or the first command. From then on our inputs
        must keep coming: ``read_state`` kicks it until the stream starts."""
        self.rtde_c.setWatchdog(self.cfg.watchdog_hz)
        self.watchdog_armed = True

    def close(self) -> None:
        if self.link_lost:  # nothing to say to a dead link: keep the clients (their destructors crashed)
            _DEAD_CLIENTS.extend(c for c in (self.rtde_c, self.rtde_r, self.dashboard) if c is not None)
            self.rtde_c = self.rtde_r = self.dashboard = None
            return
        for client in (self.rtde_c, self.rtde_r):
            if client is not None:
                with contextlib.suppress(RuntimeError):
                    client.disconnect()
        if self.dashboard is not None:
            with contextlib.suppress(RuntimeError):
                self.dashboard.disconnect()
        self.rtde_c = self.rtde_r = self.dashboard = None

    def __enter__(self) -> Self:
        if self.rtde_c is None:
            self.connect()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            self.stop("backend closed")
        finally:
            self.close()

    # --- state -----------------------------------------------------------------------------------
    def _connected(self) -> None:
        if self.rtde_r is None or not self.rtde_r.isConnected() or not self.rtde_c.isConnected():
            raise self._lost("the client says it is disconnected")

    def status(self) -> UrStatus:
        """The receive interface's status fields. Each getter reads the newest packet, which may change
        between two of them: a stop's effects (the program paused, the robot mode) are read before its
        cause (the safety bits and mode), so that a packet that shows the effect shows the cause too,
        and a protective stop is never reported as "the control script is not running"."""
        r = self.rtde_r
        timestamp = float(r.getTimestamp())
        speed_scaling = float(r.getSpeedScaling())
        runtime_state = int(r.getRuntimeState())
        robot_mode = int(r.getRobotMode())
        safety_mode = int(r.getSafetyMode())
        safety_status_bits = int(r.getSafetyStatusBits())
        return UrStatus(timestamp, robot_mode, safety_mode, safety_status_bits, runtime_state, speed_scaling)

    def _lost(self, why: str) -> BackendError:
        self.link_lost = True
        self.streaming = False
        return BackendError(f"lost the connection to the UR controller: {why}")

    def read_state(self) -> RobotState:
        if self.link_lost:
            raise BackendError("lost the connection to the UR controller")
        try:
            return self._read_state()
        except BackendError:
            raise
        except RuntimeError as err:  # ur_rtde raises boost's errors on a dead socket
            raise self._lost(str(err)) from None

    def _read_state(self) -> RobotState:
        self._connected()
        if not self.watchdog_armed:
            self._arm_watchdog()
        elif not self.streaming and self.stopped_reason is None:
            self.rtde_c.kickWatchdog()
        r = self.rtde_r
        st = self.status()
        now = time.monotonic()
        if st.timestamp != self._last_ts:
            self._last_ts, self._last_change = st.timestamp, now
        elif now - self._last_change > self.cfg.state_timeout_s:
            quiet = (now - self._last_change) * 1e3
            raise self._lost(f"no new state for {quiet:.0f} ms (state_timeout_s {self.cfg.state_timeout_s})")
        q = frozen_array(np.array(r.getActualQ(), dtype=np.float64), (6,))
        dq = frozen_array(np.array(r.getActualQd(), dtype=np.float64), (6,))
        pstop = bool(st.safety_status_bits & SAFETY_BIT_PROTECTIVE)
        return RobotState(st.timestamp, q, dq, pstop, None if pstop else st.fault())

    # --- commands --------------------------------------------------------------------------------
    def command(self, sp: Setpoint) -> Setpoint:
        if self.link_lost:
            raise BackendError("lost the connection to the UR controller")
        try:
            return self._command(sp)
        except BackendError:
            raise
        except RuntimeError as err:  # ur_rtde raises boost's errors on a dead socket
            raise self._lost(str(err)) from None

    def _command(self, sp: Setpoint) -> Setpoint:
        if self.stopped_reason is not None:
            if self.rtde_c is not None and self.rtde_c.isConnected():
                self.rtde_c.kickWatchdog()
            return Setpoint.hold(sp.t, np.asarray(self.rtde_r.getActualQ()) if self.rtde_r else sp.q)
        q = np.asarray(sp.q, dtype=np.float64)
        if not np.all(np.isfinite(q)):
            raise BackendError("refusing a non-finite setpoint")
        self._connected()
        if not self.watchdog_armed:
            self._arm_watchdog()
        ok = self.rtde_c.servoJ(q.tolist(), 0.0, 0.0, self.info.servo_period_s, self.cfg.lookahead_s, self.cfg.gain)
        if not ok:
            st = self.status()
            why = "protective stop" if st.safety_status_bits & SAFETY_BIT_PROTECTIVE else st.fault()
            raise BackendError(f"servoJ returned False ({why or 'the controller refused it'})")
        self.streaming = True
        self.commands += 1
        return sp

    def stop(self, reason: str) -> None:
        """servoStop, then stopJ (idempotent; the first reason is kept)."""
        if self.stopped_reason is None:
            self.stopped_reason = reason
        c = self.rtde_c
        if c is None or self.link_lost or not c.isConnected():
            self.streaming = False
            return
        if self.streaming:
            try:
                c.servoStop(STOP_DECELERATION)
                c.stopJ(STOP_DECELERATION, False)
            except RuntimeError:
                pass
            self.streaming = False

    def recover_protective_stop(self) -> None:
        """Unlock a protective stop on the dashboard and restart the control script; return once the
        state shows the robot ready (``_wait_ready``), or raise a ``BackendError`` naming what still
        stands after the config's ``ready_timeout_s``."""
        if self.dashboard is None or self.rtde_c is None:
            raise BackendError("not connected")
        try:
            self.dashboard.unlockProtectiveStop()
        except RuntimeError as err:  # the dashboard's "Cannot unlock protective stop": an e-stop, or no stop
            st = self.status()
            raise BackendError(f"cannot recover: {err} ({st.fault() or 'no protective stop to unlock'})") from None
        self.rtde_c.reuploadScript()
        self.stopped_reason = None
        self._arm_watchdog()  # a new script: its watchdog is armed again
        why = self._wait_ready(self.cfg.ready_timeout_s, kick=True)
        if why is not None:
            raise BackendError(f"the robot did not recover from the protective stop: {why}")

    def _wait_ready(self, timeout_s: float, kick: bool) -> str | None:
        """Wait until the receive interface reports the robot ready (the script playing, no stop or
        fault) and return None, or return what still stands after ``timeout_s``. The control
        interface starts its script and sees it running on its own receive stream; ours lags it by a
        packet or more under load. ``kick`` feeds an armed watchdog while waiting."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.status()
            why = "protective stop" if st.safety_status_bits & SAFETY_BIT_PROTECTIVE else st.fault()
            if why is None:
                return None
            if time.monotonic() > deadline:
                return f"{why} (after waiting {timeout_s} s)"
            if kick:
                self.rtde_c.kickWatchdog()
            time.sleep(0.005)


def open_rtde_backend(cfg: RtdeConfig, start_q: FloatArray | None = None) -> tuple[RtdeBackend, None]:
    """Build and connect (for the servo process, which takes ``(backend, world)``; no world on a robot)."""
    b = RtdeBackend(cfg, start_q)
    b.connect()
    return b, None


def rtde_backend_factory(cfg: RtdeConfig, start_q: FloatArray | None = None) -> partial[tuple[RtdeBackend, None]]:
    """A picklable factory of the connected backend, for a spawned servo process."""
    return partial(open_rtde_backend, cfg, None if start_q is None else np.asarray(start_q, dtype=np.float64))
