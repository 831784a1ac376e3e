"""Fault injection: the sim backend with a scenario's faults fired at their times."""

from __future__ import annotations

import numpy as np

from imrl_ctrl.backends.base import BackendError
from imrl_ctrl.backends.mujoco import MujocoBackend
from imrl_ctrl.clock import SimClock
from imrl_ctrl.scenario.schema import FaultEntry
from imrl_ctrl.types import RobotState, Setpoint


class FaultInjector:
    """The sim backend with the scenario's faults injected at their times; records every command."""

    def __init__(self, inner: MujocoBackend, clock: SimClock, faults: list[FaultEntry], t0: float) -> None:
        self.inner, self.clock, self.t0 = inner, clock, t0
        self.info = inner.info
        self.pending = sorted(faults, key=lambda f: f.t)
        self.fired: list[tuple[float, str]] = []
        self.nonfinite_commands = 0

    def __enter__(self) -> FaultInjector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.inner.stop("backend closed")

    def read_state(self) -> RobotState:
        return self.inner.read_state()

    def command(self, sp: Setpoint) -> Setpoint:
        if not (np.all(np.isfinite(sp.q)) and np.all(np.isfinite(sp.dq))):
            self.nonfinite_commands += 1
        now = self.clock.now()
        if self.pending and self.pending[0].t <= now - self.t0 + 1e-9:  # one fault per servo tick
            f = self.pending.pop(0)
            self.fired.append((now, f.kind))
            if f.kind == "protective_stop":
                self.inner.trigger_protective_stop()
            elif f.kind == "backend_error":
                raise BackendError("injected backend error")
            elif f.kind == "servo_overrun" and f.duration_s is not None:
                self.clock.sleep_until(now + f.duration_s)  # the servo stalls; the robot runs on the last command
        return self.inner.command(sp)

    def stop(self, reason: str) -> None:
        self.inner.stop(reason)
