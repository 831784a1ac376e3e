"""The Backend protocol: what the executor needs from a robot, simulated or real."""

from __future__ import annotations

from types import TracebackType
from typing import Protocol, Self

from imrl_ctrl.types import BackendInfo, RobotState, Setpoint


class BackendError(RuntimeError):
    """The robot or its connection failed; the executor stops."""


class Backend(Protocol):
    info: BackendInfo

    def __enter__(self) -> Self:
        """Connect."""
        ...

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        """Always leaves the robot stopped."""
        ...

    def read_state(self) -> RobotState: ...

    def command(self, sp: Setpoint) -> Setpoint:
        """Send a setpoint; returns what was actually applied."""
        ...

    def stop(self, reason: str) -> None:
        """Stop the robot where it is (idempotent)."""
        ...
