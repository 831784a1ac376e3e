"""Fixed-rate loop on absolute deadlines ``t0 + k * T``.

Never ``next = now + T`` after a sleep (that drifts). A tick that starts late by more than a
whole period skips the deadlines it missed (they are counted, never bunched: the loop does
not run several ticks back to back to catch up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from imrl_ctrl.clock import Clock


@dataclass(frozen=True)
class Tick:
    """One tick: index ``k``, its deadline ``scheduled`` [s], when it really began ``actual`` [s],
    ``lateness`` = actual - scheduled [s], and ``skipped`` deadlines dropped before it."""

    k: int
    scheduled: float
    actual: float
    lateness: float
    skipped: int


class RateLoop:
    """Yields ticks at ``period_s`` on ``clock``, starting at ``t0`` (default: now).

    Counters: ``ticks`` run, ``missed`` deadlines skipped, ``late_ticks`` that began more than
    ``late_fraction`` of a period after their deadline (or skipped some), ``consecutive_late``.
    """

    def __init__(self, clock: Clock, period_s: float, t0: float | None = None, late_fraction: float = 0.5) -> None:
        if not (period_s > 0 and math.isfinite(period_s)):
            raise ValueError(f"period_s must be a positive finite number of seconds, got {period_s}")
        self.clock = clock
        self.period_s = period_s
        self.t0 = clock.now() if t0 is None else t0
        self._k = 0
        self.ticks = 0
        self.missed = 0
        self.late_ticks = 0
        self.consecutive_late = 0
        #: a tick that begins later than this after its deadline is a late tick [s]
        self.late_tolerance_s = late_fraction * period_s

    def deadline(self, k: int) -> float:
        return self.t0 + k * self.period_s

    def next_deadline(self) -> float:
        """The deadline the next ``wait`` sleeps to (unless it is already past) [s]."""
        return self.deadline(self._k)

    def wait(self) -> Tick:
        """Sleep until the next deadline and return the tick (its lateness measured on the clock)."""
        now = self.clock.now()
        skipped = 0
        # If we already passed one or more later deadlines, drop them: run the latest one due.
        behind = math.floor((now - self.deadline(self._k)) / self.period_s + 1e-9)
        if behind >= 1:
            skipped = behind
            self._k += behind
        scheduled = self.deadline(self._k)
        self.clock.sleep_until(scheduled)
        actual = self.clock.now()
        lateness = actual - scheduled
        tick = Tick(k=self._k, scheduled=scheduled, actual=actual, lateness=lateness, skipped=skipped)
        self._k += 1
        self.ticks += 1
        self.missed += skipped
        if skipped or lateness > self.late_tolerance_s:
            self.late_ticks += 1
            self.consecutive_late += 1
        else:
            self.consecutive_late = 0
        return tick
