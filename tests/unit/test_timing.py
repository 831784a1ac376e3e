"""Time parameterization (safety/timing.py): Ruckig tracking and braking under the joint limits."""

from __future__ import annotations

import numpy as np
import pytest

from safety.limits import JointLimits
from safety.timing import DIRECTION_FLOOR, State, TimeParameterizer, TimingError

DT = 0.002  # 500 Hz servo
VEL_REL_TOL = 1e-9
JERK_REL_TOL = 1e-6

# the default feeding limits (configs/safety/default.yaml on the UR3e range and speed)
LIMITS = JointLimits.make(
    np.full(6, -2.0 * np.pi + 0.1),
    np.full(6, 2.0 * np.pi - 0.1),
    np.deg2rad([90.0, 90.0, 90.0, 180.0, 180.0, 180.0]),
    [8.0, 8.0, 8.0, 16.0, 16.0, 16.0],
    [400.0, 400.0, 400.0, 800.0, 800.0, 800.0],
)
Q0 = np.array([0.744, -1.209, 1.689, 1.541, 0.904, -0.664])


def _tp(s: State | None = None) -> TimeParameterizer:
    tp = TimeParameterizer(LIMITS, DT)
    tp.reset(Q0)
    if s is not None:
        tp.commit(s)
    return tp


def _assert_within_limits(states: list[State], prev: State) -> None:
    """Every state within velocity and acceleration limits, and the jerk between consecutive
    setpoints (difference of accelerations over one period) within the jerk limit."""
    ddq = np.array([prev.ddq] + [s.ddq for s in states])
    dq = np.array([s.dq for s in states])
    assert np.all(np.abs(dq) <= LIMITS.velocity_max * (1 + VEL_REL_TOL)), np.max(np.abs(dq) / LIMITS.velocity_max)
    assert np.all(np.abs(ddq) <= LIMITS.acceleration_max * (1 + VEL_REL_TOL))
    jerk = np.abs(np.diff(ddq, axis=0)) / DT
    assert np.all(jerk <= LIMITS.jerk_max * (1 + JERK_REL_TOL)), np.max(jerk / LIMITS.jerk_max)


def _run_track(tp: TimeParameterizer, goal_q, goal_dq, n: int) -> list[State]:
    out = []
    for k in range(n):
        gq = goal_q(k) if callable(goal_q) else goal_q
        s = tp.track(np.asarray(gq, dtype=np.float64), np.asarray(goal_dq, dtype=np.float64))
        tp.commit(s)
        out.append(s)
    return out


def test_track_is_not_committed_until_commit() -> None:
    """track() returns a candidate and leaves the committed state alone; commit() adopts it."""
    tp = _tp()
    goal = Q0 + 1.0
    a = tp.track(goal, np.zeros(6))
    assert np.array_equal(tp.state.q, Q0) and tp.state.at_rest(0.0)
    b = tp.track(goal, np.zeros(6))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.ddq, b.ddq)  # no trace of the first call
    assert np.all(a.ddq > 0.0)
    tp.commit(a)
    assert tp.state is a


def test_track_static_far_goal_within_limits_reaches_and_rests() -> None:
    """Toward a far static goal every committed state respects velocity, acceleration and jerk
    limits; the setpoint reaches the goal exactly and comes to rest."""
    tp = _tp()
    goal = Q0 + np.array([2.0, -1.5, 1.0, -3.0, 2.5, 0.2])
    states = _run_track(tp, goal, np.zeros(6), 2000)  # 4 s: > 3 rad / 1.57 rad/s + ramps
    _assert_within_limits(states, State.rest(Q0))
    # the far joints actually reach their velocity limit (the run tests the cap, not a slow crawl)
    peak = np.max(np.abs([s.dq for s in states]), axis=0)
    assert np.all(peak[[0, 1, 3, 4]] > 0.99 * LIMITS.velocity_max[[0, 1, 3, 4]])
    end = tp.state
    np.testing.assert_allclose(end.q, goal, atol=1e-9)
    assert end.at_rest(1e-9) and np.all(np.abs(end.ddq) <= 1e-9)


def test_track_follows_a_reference_moving_at_constant_speed() -> None:
    """A reference moving at a constant speed within the limits, started 0.3 rad ahead, is chased
    within every limit all the way, with an error that keeps shrinking toward zero.

    Found: convergence is slow (about 1/t): Ruckig is given the reference's current position as a
    static target, so each tick it plans to arrive a few ms ahead and the lag is shed only a
    little per tick (~4 mrad after 3 s at 0.94 rad/s). See the next test for exact following."""
    tp = _tp()
    v = 0.6 * LIMITS.velocity_max * np.array([1, -1, 1, -1, 1, -1])
    start = Q0 + np.array([0.3, -0.3, 0.2, 0.1, -0.1, 0.0])

    def ref(k: int) -> np.ndarray:
        return start + v * (k + 1) * DT  # the reference at the time the candidate is sampled

    states = _run_track(tp, ref, v, 1500)
    _assert_within_limits(states, State.rest(Q0))
    err = np.max(np.abs(np.array([s.q - ref(k) for k, s in enumerate(states)])), axis=1)
    assert err[0] > 0.1  # it did start behind
    assert np.all(np.diff(err[500:]) <= 1e-12)  # once alongside, the error only shrinks
    assert err[-1] < 0.01 and err[-1] < 0.5 * err[750]
    np.testing.assert_allclose(states[-1].dq, v, atol=0.01)


def test_track_stays_with_a_caught_reference() -> None:
    """Once on a reference moving at constant speed (same position and velocity, no acceleration)
    the setpoint stays with it: within 2e-4 rad over 2 s (it leads by ~1e-7 rad per tick:
    each tick's time-optimal plan arrives a little early)."""
    v = 0.6 * LIMITS.velocity_max * np.array([1, -1, 1, -1, 1, -1])
    tp = _tp(State(Q0.copy(), v.copy(), np.zeros(6)))
    states = _run_track(tp, lambda k: Q0 + v * (k + 1) * DT, v, 1000)
    err = np.array([s.q - (Q0 + v * (k + 1) * DT) for k, s in enumerate(states)])
    assert np.max(np.abs(err)) < 2e-4
    np.testing.assert_allclose([s.dq for s in states], np.broadcast_to(v, (1000, 6)), atol=1e-9)


@pytest.mark.parametrize("distance", [0.02, 0.1, 0.5])
def test_track_with_huge_reference_velocity_never_backs_away(distance: float) -> None:
    """Toward a reference with an arbitrary velocity (a jumping policy's hold) no joint ever moves
    away from the goal: the reference velocity is capped at what can be reached straight on."""
    tp = _tp()
    sign = np.array([1, -1, 1, -1, 1, -1], dtype=np.float64)
    goal = Q0 + sign * distance
    states = _run_track(tp, goal, 100.0 * sign, 400)
    q = np.array([Q0] + [s.q for s in states])
    dq = np.array([s.dq for s in states])
    # the tick at which each joint first gets to the goal (the static goal here is then behind it)
    arrived = np.argmax((q[1:] - goal) * sign >= 0.0, axis=0)
    assert np.all(np.any((q[1:] - goal) * sign >= 0.0, axis=0)), "every joint gets to the goal"
    assert np.all(arrived > 10)
    for j in range(6):
        n = arrived[j] + 1
        assert np.all(dq[:n, j] * sign[j] >= -1e-12), (j, np.min(dq[:n, j] * sign[j]))
        assert np.all(np.diff(q[: n + 1, j]) * sign[j] >= -1e-12)
        # it arrives moving (the run-up the cap allows), not crawling
        assert dq[n - 1, j] * sign[j] > 0.1
    _assert_within_limits(states, State.rest(Q0))


@pytest.mark.parametrize("speed", [0.05, 0.3, 0.785])
def test_track_of_a_reference_starting_at_rest_never_backs_away(speed: float) -> None:
    """A reference that starts where the robot rests and moves at a constant speed (the pipeline's
    first-order hold right after a new target) is followed without any joint moving against it."""
    sign = np.array([1, -1, 1, -1, 1, -1], dtype=np.float64)
    v = speed * sign
    tp = _tp()
    states = _run_track(tp, lambda k: Q0 + v * (k + 1) * DT, v, 50)
    dq = np.array([s.dq for s in states])
    assert np.all(dq * sign >= -1e-12), np.min(dq * sign)


def _random_in_limit_state(rng: np.random.Generator) -> State:
    """q, dq, ddq within the limits, with the velocity reached when the acceleration is ramped to
    zero at the jerk limit also within the limit (else no stop can stay within it)."""
    vmax, amax, jmax = LIMITS.velocity_max, LIMITS.acceleration_max, LIMITS.jerk_max
    ddq = rng.uniform(-1.0, 1.0, 6) * amax
    headroom = vmax - ddq * np.abs(ddq) / (2.0 * jmax)  # bound on dq in the direction of ddq
    lo = np.where(ddq < 0.0, -headroom, -vmax)
    hi = np.where(ddq > 0.0, headroom, vmax)
    lo, hi = np.maximum(lo, -vmax), np.minimum(hi, vmax)
    dq = rng.uniform(lo, hi)
    q = rng.uniform(-1.0, 1.0, 6) * 3.0
    return State(q, dq, ddq)


@pytest.mark.parametrize("seed", range(12))
def test_brake_from_random_states_stops_within_limits_where_certified(seed: int) -> None:
    """Repeated brake()+commit from an in-limit state comes to rest within
    worst_braking_time_s() + dt, stays within velocity/acceleration/jerk limits, and comes to
    rest where braking_trajectory(state).end() said it would (the stop followed is the stop
    certified)."""
    rng = np.random.default_rng(seed)
    s0 = _random_in_limit_state(rng)
    if seed < 3:  # the corners: full speed, full acceleration in its (feasible) direction
        s0 = State(s0.q, np.sign(s0.dq) * LIMITS.velocity_max, -np.sign(s0.dq) * LIMITS.acceleration_max)
    tp = _tp(s0)
    certified = tp.braking_trajectory(s0)
    t_worst = LIMITS.worst_braking_time_s()
    assert 0.0 < certified.duration_s <= t_worst
    states = []
    for _ in range(int(np.ceil((t_worst + DT) / DT)) + 1):
        s = tp.brake()
        tp.commit(s)
        states.append(s)
        if s.at_rest(1e-9) and np.all(np.abs(s.ddq) <= 1e-9):
            break
    assert states[-1].at_rest(1e-9), "not at rest within the worst braking time"
    assert len(states) * DT <= t_worst + DT
    _assert_within_limits(states, s0)
    np.testing.assert_allclose(states[-1].q, certified.end(), atol=1e-6)
    # along the way the committed positions follow the certified stop
    for k in range(0, len(states) - 1, 10):
        np.testing.assert_allclose(states[k].q, certified.position((k + 1) * DT), atol=1e-6)


def test_brake_at_rest_holds_exactly() -> None:
    """At rest, brake() returns the same position at rest (no drift)."""
    tp = _tp()
    for _ in range(5):
        s = tp.brake()
        tp.commit(s)
    assert np.array_equal(tp.state.q, Q0) and tp.state.at_rest(0.0) and not np.any(tp.state.ddq)


def test_braking_trajectory_accessors_agree() -> None:
    """position(t), state(t) and end() sample the same stop; it starts at the
    state and ends at rest."""
    s0 = State(Q0.copy(), 0.5 * LIMITS.velocity_max, np.zeros(6))
    bt = _tp().braking_trajectory(s0)
    first = bt.state(0.0)
    np.testing.assert_allclose(first.q, Q0, atol=1e-12)
    np.testing.assert_allclose(first.dq, s0.dq, atol=1e-12)
    np.testing.assert_allclose(first.ddq, 0.0, atol=1e-12)
    last = bt.state(bt.duration_s)
    pe, ve = last.q, last.dq
    np.testing.assert_allclose(ve, 0.0, atol=1e-9)
    np.testing.assert_allclose(last.ddq, 0.0, atol=1e-9)
    np.testing.assert_allclose(pe, bt.end(), atol=0)
    ts = np.linspace(0.0, bt.duration_s, 7)
    np.testing.assert_allclose([bt.state(t).q for t in ts], np.array([bt.position(t) for t in ts]), atol=0)
    assert np.all((bt.end() - Q0) > 0.0)  # moving forward, it stops ahead


# --- states beyond the limits ------------------------------------------------------------------


@pytest.mark.parametrize("method", ["track", "brake"])
def test_state_over_velocity_limit_is_accepted_and_decelerated(method: str) -> None:
    """Contract found (Ruckig 0.19.4 does not refuse it): a committed state over the velocity limit
    is NOT a TimingError; both generators pull the velocity back within the acceleration limit,
    never raising it while it is over, and once within the limit it stays within it."""
    s0 = State(Q0.copy(), 1.5 * LIMITS.velocity_max, np.zeros(6))
    tp = _tp(s0)
    speeds = [np.abs(s0.dq)]
    for _ in range(150):
        s = tp.track(Q0 + 5.0, np.zeros(6)) if method == "track" else tp.brake()
        tp.commit(s)
        speeds.append(np.abs(s.dq))
        assert np.all(np.abs(s.ddq) <= LIMITS.acceleration_max * (1 + VEL_REL_TOL))
    speeds = np.array(speeds)
    vmax = LIMITS.velocity_max * (1 + VEL_REL_TOL)
    over = speeds[:-1] > vmax
    assert np.all(np.diff(speeds, axis=0)[over] <= 1e-12)  # never faster while over the limit
    back = np.argmax(speeds <= vmax, axis=0)  # the first tick back within the limit
    assert np.all(speeds[-1] <= vmax) and np.all(back > 0)
    for j in range(6):
        assert np.all(speeds[back[j] :, j] <= vmax[j])  # and it stays within it


@pytest.mark.parametrize("field", ["dq", "ddq"])
def test_non_finite_velocity_or_acceleration_raises_timing_error(field: str) -> None:
    """A non-finite velocity or acceleration is refused with TimingError by track, brake and
    braking_trajectory, never answered."""
    vals = {"q": Q0.copy(), "dq": np.zeros(6), "ddq": np.zeros(6)}
    vals[field][2] = np.nan
    s0 = State(vals["q"], vals["dq"], vals["ddq"])
    tp = _tp(s0)
    with pytest.raises(TimingError, match="track"):
        tp.track(Q0, np.zeros(6))
    with pytest.raises(TimingError, match="brake"):
        tp.brake()
    with pytest.raises(TimingError, match="braking"):
        tp.braking_trajectory(s0)


def test_non_finite_position_raises_in_track() -> None:
    """A non-finite committed position is refused by track with TimingError."""
    q = Q0.copy()
    q[0] = np.inf
    tp = _tp(State.rest(q))
    with pytest.raises(TimingError, match="track"):
        tp.track(Q0, np.zeros(6))


def test_non_finite_position_raises_in_brake() -> None:
    """A non-finite position is refused by brake and braking_trajectory too (not answered with NaN)."""
    q = Q0.copy()
    q[0] = np.nan
    s0 = State.rest(q)
    tp = _tp(s0)
    with pytest.raises(TimingError):
        tp.brake()
    with pytest.raises(TimingError):
        tp.braking_trajectory(s0)


@pytest.mark.parametrize("seed", range(4))
def test_tracking_a_ramp_from_rest_stays_on_its_straight_joint_line(seed: int) -> None:
    """From rest toward a first-order-hold ramp along a direction, every joint moves the way of the
    ramp, and every joint above its limits' floor covers the same fraction of it: the path is the
    straight joint-space line. (The wrist's
    limits are twice the shoulder's; with the limits scaled by each joint's share alone, the wrist
    ran ahead of the line, and a joint with a small share first backed away: beside a bowl wall
    that was into the wall, and the layer stopped every plan there.)"""
    rng = np.random.default_rng(seed)
    d = rng.uniform(-0.05, 0.05, 6)
    d[rng.integers(0, 6)] = 0.002 * np.sign(rng.normal())  # one joint barely moves
    tp = _tp()
    period = 0.1
    rows = []
    for k in range(1, 30):
        t = k * DT
        s = tp.track(Q0 + d * min(t / period, 1.0), d / period if t < period else np.zeros(6), Q0 + d, d)
        tp.commit(s)
        rows.append(s)
    for s in rows:
        moved = s.q - Q0
        assert np.all(moved * d >= -1e-15), "a joint moved against the ramp"
        frac = moved / d
        share = np.abs(d) / np.max(np.abs(d))
        k = np.min(LIMITS.jerk_max / share)
        big = share * k >= DIRECTION_FLOOR * LIMITS.jerk_max  # a joint at its floor may run ahead
        assert np.ptp(frac[big]) <= 1e-6 + 1e-3 * np.max(np.abs(frac)), frac
