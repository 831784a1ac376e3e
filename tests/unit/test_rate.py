"""RateLoop on absolute deadlines t0 + k*T, driven by FakeClock; SimClock on a fake world.

Periods are powers of two (0.5 s, 0.25 s) so that every deadline t0 + k*T is exact in binary
floating point and can be compared with ``==``.
"""

from __future__ import annotations

import math

import pytest

from imrl_ctrl.clock import FakeClock, SimClock
from imrl_ctrl.rate import RateLoop

T = 0.5


def _loop(t0: float = 0.0, period: float = T) -> tuple[FakeClock, RateLoop]:
    clock = FakeClock(t0)
    return clock, RateLoop(clock, period)


# --- deadlines ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("t0", "period"), [(0.0, 0.5), (10.0, 0.25), (3.0, 0.125)])
def test_deadlines_are_exactly_on_the_grid(t0: float, period: float) -> None:
    clock, loop = _loop(t0, period)
    assert loop.t0 == t0  # default t0 is the clock's now
    ticks = []
    for _ in range(20):
        ticks.append(loop.wait())
        clock.advance(period / 4)  # some work inside the tick, well within the period
    assert [t.k for t in ticks] == list(range(20))
    assert [t.scheduled for t in ticks] == [t0 + k * period for k in range(20)]
    assert [t.actual for t in ticks] == [t0 + k * period for k in range(20)]
    assert all(t.lateness == 0.0 and t.skipped == 0 for t in ticks)
    assert loop.ticks == 20 and loop.missed == 0 and loop.late_ticks == 0


def test_sleeps_requested_equal_the_deadlines() -> None:
    clock, loop = _loop(10.0, 0.25)
    for _ in range(8):
        loop.wait()
        clock.advance(0.1)
    assert clock.sleeps == [10.0 + k * 0.25 for k in range(8)]


def test_explicit_t0_overrides_clock_now() -> None:
    clock = FakeClock(1.0)
    loop = RateLoop(clock, T, t0=2.0)
    tick = loop.wait()
    assert tick.scheduled == 2.0 and clock.now() == 2.0
    assert loop.deadline(3) == 3.5


def test_no_drift_with_a_non_dyadic_period() -> None:
    """next = t0 + k*T, never now + T: after 1000 ticks the deadline is t0 + 1000*T, not a float sum."""
    clock, loop = _loop(0.0, 0.1)
    for _ in range(1000):
        tick = loop.wait()
        clock.advance(0.03)
    assert tick.scheduled == 0.0 + 999 * 0.1
    assert clock.sleeps[-1] == 999 * 0.1


# --- overruns -----------------------------------------------------------------------------------


def test_overrun_by_half_a_period_is_late_but_skips_nothing() -> None:
    clock, loop = _loop()
    loop.wait()  # k = 0 at t = 0
    clock.advance(T + 0.5 * T)  # the work ends half a period after the next deadline
    tick = loop.wait()
    assert tick.k == 1
    assert tick.scheduled == T
    assert tick.actual == 1.5 * T
    assert tick.lateness == 0.5 * T
    assert tick.skipped == 0
    assert loop.missed == 0
    # exactly late_fraction (0.5) of a period is the tolerance: "more than" counts as a late tick
    assert loop.late_ticks == 0


def test_overrun_beyond_the_late_tolerance_counts_a_late_tick() -> None:
    clock, loop = _loop()
    loop.wait()
    clock.advance(T + 0.75 * T)
    tick = loop.wait()
    assert tick.skipped == 0 and tick.lateness == 0.75 * T
    assert loop.late_ticks == 1 and loop.consecutive_late == 1 and loop.missed == 0


def test_overrun_of_2_7_periods_skips_two_deadlines_and_stays_on_the_grid() -> None:
    clock, loop = _loop()
    loop.wait()  # k = 0 at 0
    clock.advance(T + 2.7 * T)  # work ends 2.7 T after deadline 1: deadlines 1, 2 (and 3 is due)
    late = loop.wait()
    assert late.skipped == 2
    assert loop.missed == 2
    assert late.k == 3
    assert late.scheduled == 3 * T  # the latest deadline due, on the grid
    assert late.actual == pytest.approx(3.7 * T)
    assert late.lateness == pytest.approx(0.7 * T)
    assert loop.late_ticks == 1  # a tick that skipped deadlines is late
    # never bunched: only that one tick ran at once; the next ones wait for their own deadlines
    n_sleeps = len(clock.sleeps)
    nxt = loop.wait()
    assert nxt.k == 4 and nxt.skipped == 0
    assert nxt.scheduled == 4 * T and nxt.actual == 4 * T and nxt.lateness == 0.0
    assert clock.sleeps[n_sleeps:] == [4 * T]
    after = loop.wait()
    assert after.scheduled == 5 * T and after.actual == 5 * T
    assert loop.missed == 2 and loop.consecutive_late == 0


@pytest.mark.parametrize(
    ("work", "skipped", "k"),
    [
        (0.9 * T, 0, 1),  # on time
        (1.99 * T, 0, 1),  # just under a whole period late
        (2.0 * T, 1, 2),  # exactly on deadline 2: deadline 1 dropped, deadline 2 runs on time
        (2.7 * T, 1, 2),  # work of 2.7 T from tick 0: deadline 1 dropped, deadline 2 runs 0.7 T late
        (5.25 * T, 4, 5),
    ],
)
def test_skipped_deadlines_for_a_given_work_duration(work: float, skipped: int, k: int) -> None:
    clock, loop = _loop()
    loop.wait()
    clock.advance(work)
    tick = loop.wait()
    assert tick.skipped == skipped
    assert tick.k == k
    assert tick.scheduled == k * T
    assert tick.actual == max(work, k * T)
    assert loop.missed == skipped


def test_a_tick_landing_exactly_on_a_later_deadline_is_on_time_but_late_for_the_skip() -> None:
    clock, loop = _loop()
    loop.wait()
    clock.advance(2 * T)
    tick = loop.wait()
    assert tick.lateness == 0.0 and tick.skipped == 1
    assert loop.late_ticks == 1  # skipping counts as late


def test_consecutive_late_resets_after_an_on_time_tick() -> None:
    clock, loop = _loop()
    loop.wait()
    clock.advance(T + 0.8 * T)  # tick 1 begins 0.8 T late
    for expected in (1, 2, 3):
        tick = loop.wait()
        assert tick.lateness == pytest.approx(0.8 * T) and tick.skipped == 0
        assert loop.consecutive_late == expected
        clock.advance(T)  # a full period of work from a late start: the next tick is 0.8 T late too
    assert loop.missed == 0
    # the 4th tick (0.8 T late) ran at once; now a short tick lets the loop sleep to its deadline again
    tick = loop.wait()
    assert loop.consecutive_late == 4
    clock.advance(0.1 * T)  # short work: the next tick sleeps until its deadline
    tick = loop.wait()
    assert tick.lateness == 0.0
    assert loop.consecutive_late == 0
    assert loop.late_ticks == 4
    clock.advance(T + 0.8 * T)
    loop.wait()
    assert loop.consecutive_late == 1 and loop.late_ticks == 5


@pytest.mark.parametrize("period", [0.0, -0.5, math.nan, math.inf, -math.inf])
def test_invalid_period_raises_naming_period_s(period: float) -> None:
    with pytest.raises(ValueError, match="period_s"):
        RateLoop(FakeClock(), period)


# --- SimClock -----------------------------------------------------------------------------------


class _World:
    """A Steppable: time advances by dt per step (time = n * dt, no accumulated rounding)."""

    def __init__(self, dt: float) -> None:
        self._dt = dt
        self.n = 0

    @property
    def time(self) -> float:
        return self.n * self._dt

    @property
    def dt(self) -> float:
        return self._dt

    def step(self) -> None:
        self.n += 1


class _AccumulatingWorld(_World):
    """Like MuJoCo: time += dt each step (rounding accumulates)."""

    def __init__(self, dt: float) -> None:
        super().__init__(dt)
        self._t = 0.0

    @property
    def time(self) -> float:
        return self._t

    def step(self) -> None:
        self.n += 1
        self._t += self._dt


def test_simclock_steps_until_time_reaches_t() -> None:
    world = _World(0.25)
    clock = SimClock(world)
    assert clock.now() == 0.0
    clock.sleep_until(1.0)
    assert world.n == 4 and clock.now() == 1.0
    clock.sleep_until(1.1)  # less than half a step past the world: the clock moves, the world not
    assert world.n == 4 and clock.now() == 1.1
    clock.sleep_until(1.2)  # more than half a step behind: one step
    assert world.n == 5 and clock.now() == 1.2
    clock.sleep_until(0.5)  # in the past: no step, the clock never goes back
    assert world.n == 5 and clock.now() == 1.2
    clock.sleep_until(1.25)  # the world is already there: no step
    assert world.n == 5


@pytest.mark.parametrize(("physics_dt", "steps_per_100_ticks"), [(0.002, 100), (0.004, 50), (0.001, 200)])
def test_simclock_physics_at_a_divisor_or_multiple_of_the_servo_rate(
    physics_dt: float, steps_per_100_ticks: int
) -> None:
    world = _AccumulatingWorld(physics_dt)
    clock = SimClock(world)
    for k in range(1, 101):
        clock.sleep_until(k * 0.002)  # a 500 Hz servo
        assert clock.now() == k * 0.002  # deadlines are met exactly in simulation
        assert abs(world.time - clock.now()) <= physics_dt / 2 + 1e-12
    assert world.n == steps_per_100_ticks


@pytest.mark.parametrize("world_cls", [_World, _AccumulatingWorld])
def test_simclock_takes_the_fewest_steps_with_float_dt(world_cls: type[_World]) -> None:
    dt = 0.002
    world = world_cls(dt)
    clock = SimClock(world)
    for k in range(1, 600):
        clock.sleep_until(k * dt)
        assert world.n == k  # never one step too many because k * dt rounded a hair above time
        assert clock.now() >= k * dt - 1e-6 * dt


def test_simclock_drives_a_rate_loop() -> None:
    world = _World(0.125)
    loop = RateLoop(SimClock(world), 0.5)
    ticks = [loop.wait() for _ in range(5)]
    assert [t.scheduled for t in ticks] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert world.n == 16 and all(t.lateness == 0.0 for t in ticks)
