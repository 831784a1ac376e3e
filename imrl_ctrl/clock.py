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
    """Simulated time: ``sleep_until(t)`` moves the clock to ``t`` and steps the world to it.

    The world steps whenever its time is more than half a physics step behind the clock, so a
    physics step that is a multiple of the servo period (physics at a divisor of the servo rate)
    steps on every n-th tick, and a smaller one steps several times per tick. ``now()`` is the
    clock's own (servo) time, so a deadline is met exactly in simulation.
    """

    def __init__(self, world: Steppable) -> None:
        self._world = world
        self._t = world.time
        self._half = world.dt * 0.5

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        self._t = max(self._t, t)
        while self._world.time < self._t - self._half - 1e-12:
            self._world.step()


class MonotonicClock:
    """OS monotonic time since construction; sleeps coarsely, then spins the last ``spin_s``.

    ur_rtde does the same (sleeps to within about 300 us, then busy-waits), because
    ``time.sleep`` on a general-purpose kernel overshoots by 50-1000 us.
    """

    def __init__(self, spin_s: float = 0.0003, epoch: float | None = None, offset: float = 0.0) -> None:
        self._t0 = time.monotonic() if epoch is None else epoch
        self._offset = offset
        self._spin_s = spin_s

    def now(self) -> float:
        """Seconds since ``epoch`` (a ``time.monotonic()`` reading, default: construction) plus ``offset``."""
        return time.monotonic() - self._t0 + self._offset

    def sleep_until(self, t: float) -> None:
        remaining = t - self.now()
        if remaining > self._spin_s:
            time.sleep(remaining - self._spin_s)
        while self.now() < t:
            pass


class RealtimeSimClock:
    """Sim physics paced to the wall clock: ``sleep_until(t)`` steps the world to sim time t, then
    waits until wall time t. ``now()`` is wall time since ``epoch`` (a ``time.monotonic()`` reading,
    default: construction) plus the world's time then, so lateness is real lateness.

    ``physics_s`` accumulates the wall time spent stepping physics and ``last_physics_s`` is the
    last call's: when stepping one servo period takes longer than the period, the physics (not the
    control) cannot keep up with the wall clock.
    """

    def __init__(self, world: Steppable, epoch: float | None = None, spin_s: float = 0.0003) -> None:
        self._sim = SimClock(world)
        self._world = world
        self._epoch = time.monotonic() if epoch is None else epoch
        self._offset = world.time
        self._spin_s = spin_s
        self.physics_s = 0.0
        self.last_physics_s = 0.0

    def now(self) -> float:
        return time.monotonic() - self._epoch + self._offset

    def sleep_until(self, t: float) -> None:
        t0 = time.perf_counter()
        self._sim.sleep_until(t)
        self.last_physics_s = time.perf_counter() - t0
        self.physics_s += self.last_physics_s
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
