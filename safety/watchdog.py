"""Graded watchdogs: policy silence, backend faults and protective stops, repeated missed deadlines.

Each check returns what to do and counts what it saw (the counters go to telemetry):

* the policy has sent no valid target for ``hold_after_s``: decelerate and hold (the robot
  keeps servoing its stop, nothing is faulted; a new valid target resumes);
* for ``stop_after_s``: stop, FAULTED;
* a backend error or a protective stop: stop, FAULTED;
* ``late_tick_fault_count`` late servo ticks in a row: FAULTED;
* the measured joints farther than ``tracking_fault_rad`` from the setpoint commanded the tick
  before (any joint): FAULTED. The layer certified the setpoints, with a tracking envelope; a robot
  that far off them is not on the certified path (a lagging controller, a collision, a slider).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


class Action(enum.Enum):
    OK = "ok"
    HOLD = "hold"
    STOP = "stop"


@dataclass
class Watchdog:
    hold_after_s: float
    stop_after_s: float
    late_tick_fault_count: int
    tracking_fault_rad: float = math.inf
    counters: dict[str, int] = field(default_factory=dict)
    _last_target_t: float = 0.0
    _holding: bool = False

    def __post_init__(self) -> None:
        if not 0.0 < self.hold_after_s < self.stop_after_s:
            raise ValueError(f"need 0 < hold_after_s < stop_after_s, got {self.hold_after_s} and {self.stop_after_s}")
        if self.late_tick_fault_count < 1:
            raise ValueError(f"late_tick_fault_count must be >= 1, got {self.late_tick_fault_count}")
        if not self.tracking_fault_rad > 0.0:
            raise ValueError(f"tracking_fault_rad must be > 0, got {self.tracking_fault_rad}")
        keys = ("silence_holds", "silence_stops", "backend_faults", "protective_stops", "late_tick_faults")
        for k in (*keys, "tracking_faults"):
            self.counters.setdefault(k, 0)

    def reset(self, now: float) -> None:
        """A fresh start: the policy gets the full grace time from ``now``."""
        self._last_target_t = now
        self._holding = False

    def target_received(self, now: float) -> None:
        self._last_target_t = now
        self._holding = False

    def silence(self, now: float) -> tuple[Action, str]:
        """What to do about how long the policy has been silent at ``now``."""
        quiet = now - self._last_target_t
        if quiet > self.stop_after_s:
            self.counters["silence_stops"] += 1
            return Action.STOP, f"policy silent for {quiet:.3f} s (stop after {self.stop_after_s} s)"
        if quiet > self.hold_after_s:
            if not self._holding:
                self._holding = True
                self.counters["silence_holds"] += 1
            return Action.HOLD, f"policy silent for {quiet:.3f} s (hold after {self.hold_after_s} s)"
        return Action.OK, ""

    def backend(self, protective_stop: bool, error: str | None) -> str | None:
        """The fault reason when the backend reports an error or a protective stop, else None."""
        if error is not None:
            self.counters["backend_faults"] += 1
            return f"backend error: {error}"
        if protective_stop:
            self.counters["protective_stops"] += 1
            return "protective stop"
        return None

    def tracking(self, q_measured: NDArray[np.float64], q_commanded: NDArray[np.float64]) -> str | None:
        """The fault reason when a measured joint is over ``tracking_fault_rad`` from its setpoint."""
        reason = tracking_fault(q_measured, q_commanded, self.tracking_fault_rad)
        if reason is not None:
            self.counters["tracking_faults"] += 1
        return reason

    def deadlines(self, consecutive_late: int) -> str | None:
        """The fault reason once ``late_tick_fault_count`` ticks in a row were late, else None."""
        if consecutive_late >= self.late_tick_fault_count:
            self.counters["late_tick_faults"] += 1
            return f"{consecutive_late} late servo ticks in a row (a deadline missed by over half a period)"
        return None


def tracking_fault(q_measured: NDArray[np.float64], q_commanded: NDArray[np.float64], bound_rad: float) -> str | None:
    """Why the robot is off its setpoints (a measured joint over ``bound_rad`` from it, or NaN), or
    None: the tracking check of both executors (``Watchdog.tracking``, the servo process's loop)."""
    err = np.abs(np.subtract(q_measured, q_commanded))  # every servo tick: one reduction when on track
    if err.max() <= bound_rad:  # a NaN compares False: off
        return None
    j = int(np.argmax(err))
    return (
        f"tracking error: joint {j} is {err[j]:.3f} rad from its setpoint (fault above {bound_rad} rad): "
        "the robot is off the certified path"
    )
