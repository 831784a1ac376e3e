"""Clocks: time is injected, never read from the wall in control code.

``SimClock`` advances by stepping the world (deterministic, as fast as the physics allows);
``MonotonicClock`` paces to the OS monotonic clock (``--realtime`` and real robots).
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since the clock's epoch, monotonic, never wall time."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return once ``now() >= t`` (a SimClock steps the world to ``t`` instead)."""
        ...


class Steppable(Protocol):
    """Something that advances simulated time by fixed steps."""

    @property
    def time(self) -> float: ...

    @property
    def dt(self) -> float: ...

    def step(self) -> None: ...


class SimClock:
    """Simulated time: ``sleep_until(t)`` steps the world until its time reaches ``t``.

    With several policy/servo events in one physics step the world is stepped only once; a
    deadline that is not a multiple of the physics step rounds up to the next step.
    """

    def __init__(self, world: Steppable) -> None:
        self._world = world
        self._eps = world.dt * 1e-6

    def now(self) -> float:
        return self._world.time

    def sleep_until(self, t: float) -> None:
        while self._world.time < t - self._eps:
            self._world.step()


class MonotonicClock:
    """OS monotonic time since construction; sleeps coarsely, then spins the last ``spin_s``.

    ur_rtde does the same (sleeps to within about 300 us, then busy-waits), because
    ``time.sleep`` on a general-purpose kernel overshoots by 50-1000 us.
    """

    def __init__(self, spin_s: float = 0.0003) -> None:
        self._t0 = time.monotonic()
        self._spin_s = spin_s

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep_until(self, t: float) -> None:
        remaining = t - self.now()
        if remaining > self._spin_s:
            time.sleep(remaining - self._spin_s)
        while self.now() < t:
            pass


class FakeClock:
    """A clock for tests: time moves only when told (``advance``) or when ``sleep_until`` is
    called; ``work`` simulates computation that takes time inside a tick."""

    def __init__(self, t0: float = 0.0) -> None:
        self.t = t0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.sleeps.append(t)
        self.t = max(self.t, t)

    def advance(self, dt: float) -> None:
        self.t += dt
