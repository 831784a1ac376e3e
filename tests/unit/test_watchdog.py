"""Graded watchdogs (safety/watchdog.py): policy silence, backend faults, missed deadlines."""

from __future__ import annotations

import numpy as np
import pytest

from safety.watchdog import Action, Watchdog

HOLD_S, STOP_S, LATE = 0.25, 1.0, 50  # binary-exact, so the thresholds themselves are exact
T0 = 8.0


def _wd() -> Watchdog:
    wd = Watchdog(HOLD_S, STOP_S, LATE)
    wd.reset(T0)
    return wd


def test_counters_start_at_zero() -> None:
    """Every counter telemetry reads exists from construction, at 0."""
    wd = Watchdog(HOLD_S, STOP_S, LATE)
    assert wd.counters == {
        "silence_holds": 0,
        "silence_stops": 0,
        "backend_faults": 0,
        "protective_stops": 0,
        "late_tick_faults": 0,
        "tracking_faults": 0,
    }


@pytest.mark.parametrize(
    ("quiet_s", "action"),
    [
        (0.0, Action.OK),
        (0.249, Action.OK),
        (HOLD_S, Action.OK),  # the threshold itself is not yet silence
        (0.251, Action.HOLD),
        (0.999, Action.HOLD),
        (STOP_S, Action.HOLD),
        (1.001, Action.STOP),
        (50.0, Action.STOP),
    ],
)
def test_silence_thresholds(quiet_s: float, action: Action) -> None:
    """OK up to hold_after_s, HOLD past it, STOP past stop_after_s; a non-OK action gives a reason
    naming the silence and its threshold."""
    got, why = _wd().silence(T0 + quiet_s)
    assert got is action
    if action is Action.OK:
        assert why == ""
    else:
        limit = HOLD_S if action is Action.HOLD else STOP_S
        assert f"policy silent for {quiet_s:.3f} s" in why and f"after {limit} s" in why


def test_a_silence_counts_one_hold_however_many_ticks() -> None:
    """One silence counts one hold, however many ticks it lasts; a new silence after a target counts again."""
    wd = _wd()
    for k in range(1, 400):  # 0.002 s ticks up to 0.8 s of silence
        wd.silence(T0 + 0.002 * k)
    assert wd.counters["silence_holds"] == 1
    assert wd.counters["silence_stops"] == 0
    wd.target_received(T0 + 0.8)
    assert wd.silence(T0 + 0.9)[0] is Action.OK
    for k in range(1, 200):
        wd.silence(T0 + 0.8 + 0.002 * k)  # up to 0.398 s of silence (> 0.25)
    assert wd.counters["silence_holds"] == 2


def test_silence_stops_are_counted_per_call() -> None:
    """Found: the stop counter counts every call past stop_after_s (the hold counter counts once
    per silence); the pipeline returns stop on the first, so in a run it is 1 per stop."""
    wd = _wd()
    for k in range(3):
        assert wd.silence(T0 + STOP_S + 0.1 + k)[0] is Action.STOP
    assert wd.counters["silence_stops"] == 3
    assert wd.counters["silence_holds"] == 0  # it jumped straight past the hold


def test_target_received_restarts_the_grace_time() -> None:
    """A target resets the silence clock: HOLD becomes OK, and hold/stop come hold/stop seconds after it."""
    wd = _wd()
    assert wd.silence(T0 + 0.5)[0] is Action.HOLD
    wd.target_received(T0 + 0.5)
    assert wd.silence(T0 + 0.5)[0] is Action.OK
    assert wd.silence(T0 + 0.5 + 0.24)[0] is Action.OK
    assert wd.silence(T0 + 0.5 + 0.26)[0] is Action.HOLD
    assert wd.silence(T0 + 0.5 + 1.01)[0] is Action.STOP


def test_reset_restarts_the_grace_time_and_the_hold() -> None:
    """reset(now) gives the full grace time from now and a later silence counts a new hold."""
    wd = _wd()
    wd.silence(T0 + 0.5)
    wd.reset(T0 + 100.0)
    assert wd.silence(T0 + 100.2)[0] is Action.OK
    assert wd.silence(T0 + 100.3)[0] is Action.HOLD
    assert wd.counters["silence_holds"] == 2


@pytest.mark.parametrize(("hold", "stop"), [(1.0, 1.0), (1.0, 0.5), (0.0, 1.0), (-0.1, 1.0)])
def test_invalid_thresholds_raise(hold: float, stop: float) -> None:
    """hold_after_s must be positive and below stop_after_s."""
    with pytest.raises(ValueError, match="hold_after_s"):
        Watchdog(hold, stop, LATE)


@pytest.mark.parametrize("count", [0, -1])
def test_invalid_late_tick_count_raises(count: int) -> None:
    """late_tick_fault_count must be at least 1."""
    with pytest.raises(ValueError, match="late_tick_fault_count"):
        Watchdog(HOLD_S, STOP_S, count)


def test_backend_reports_errors_and_protective_stops() -> None:
    """backend(): None when all is well; an error wins over a protective stop; each is counted."""
    wd = _wd()
    assert wd.backend(False, None) is None
    assert wd.backend(True, None) == "protective stop"
    assert wd.backend(True, "socket closed") == "backend error: socket closed"
    assert wd.backend(False, "rtde timeout") == "backend error: rtde timeout"
    assert wd.counters["protective_stops"] == 1
    assert wd.counters["backend_faults"] == 2


def test_deadlines_fault_from_the_count() -> None:
    """deadlines(): None below late_tick_fault_count late ticks in a row, a reason (counted) from it on."""
    wd = _wd()
    assert wd.deadlines(0) is None
    assert wd.deadlines(LATE - 1) is None
    assert wd.counters["late_tick_faults"] == 0
    why = wd.deadlines(LATE)
    assert why is not None and f"{LATE} late servo ticks" in why
    assert wd.deadlines(LATE + 7) is not None
    assert wd.counters["late_tick_faults"] == 2


def test_counters_are_per_instance() -> None:
    """Two watchdogs do not share their counters (no mutable default shared between instances)."""
    a, b = _wd(), _wd()
    a.backend(True, None)
    assert a.counters["protective_stops"] == 1 and b.counters["protective_stops"] == 0


def test_a_robot_off_its_setpoints_is_a_tracking_fault_that_names_the_joint() -> None:
    wd = Watchdog(HOLD_S, STOP_S, LATE, tracking_fault_rad=0.1)
    q = np.zeros(6)
    assert wd.tracking(q + 0.099, q) is None
    off = q.copy()
    off[3] = -0.15
    reason = wd.tracking(off, q)
    assert reason is not None and "joint 3 is 0.150 rad" in reason and "certified path" in reason
    assert wd.tracking(np.full(6, np.nan), q) is not None, "a NaN measurement is off too"
    assert wd.counters["tracking_faults"] == 2
    assert Watchdog(HOLD_S, STOP_S, LATE).tracking(q + 10.0, q) is None, "off unless a bound is given"
    with pytest.raises(ValueError, match="tracking_fault_rad"):
        Watchdog(HOLD_S, STOP_S, LATE, tracking_fault_rad=0.0)
