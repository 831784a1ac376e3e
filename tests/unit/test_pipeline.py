"""Safety pipeline: target validation, first-order hold, tracking filter limits, last-line check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safety.limits import JointLimits
from safety.pipeline import MinimalPipeline, validate_target
from safety.segment import Segment
from safety.tracking import TrackingFilter

DT = 0.002  # 500 Hz servo
HOLD = 0.1  # 10 Hz policy
MAX_AGE = 0.3
TOL = 1e-9

# UR3e with the default margins (configs/safety/default.yaml)
LIMITS = JointLimits.make(
    np.full(6, -6.183),
    np.full(6, 6.183),
    [1.571, 1.571, 1.571, 3.142, 3.142, 3.142],
    [4.0, 4.0, 4.0, 8.0, 8.0, 8.0],
    [100.0, 100.0, 100.0, 200.0, 200.0, 200.0],
)
GOOD = np.array([0.5, -1.0, 1.5, -0.5, 0.8, -1.2])


def _pipeline(q0: np.ndarray | None = None) -> MinimalPipeline:
    p = MinimalPipeline(LIMITS, DT, HOLD, MAX_AGE)
    p.reset(np.zeros(6) if q0 is None else q0, 0.0)
    return p


# --- stage 1: validation ------------------------------------------------------------------------


def test_validate_accepts_a_good_target() -> None:
    v, a = validate_target(GOOD.tolist(), t_obs=1.0, now=1.1, limits=LIMITS, max_age_s=MAX_AGE)
    assert v.ok and v.stage == "validate" and v.reason == ""
    assert a is not None and a.dtype == np.float64 and np.array_equal(a, GOOD)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_validate_rejects_non_finite(bad: float) -> None:
    q = GOOD.copy()
    q[2] = bad
    v, a = validate_target(q, 0.0, 0.0, LIMITS, MAX_AGE)
    assert not v.ok and a is None and "finite" in v.reason


@pytest.mark.parametrize("shape", [(5,), (6, 1), (1, 6), (7,), ()])
def test_validate_rejects_wrong_shape(shape: tuple[int, ...]) -> None:
    v, a = validate_target(np.zeros(shape), 0.0, 0.0, LIMITS, MAX_AGE)
    assert not v.ok and a is None
    assert "shape" in v.reason and str(shape) in v.reason


@pytest.mark.parametrize("q", [["a", "b", "c", "d", "e", "f"], {"q": 1}, object(), [0, 0, 0, 0, 0, "x"]])
def test_validate_rejects_non_numeric(q: object) -> None:
    v, a = validate_target(q, 0.0, 0.0, LIMITS, MAX_AGE)
    assert not v.ok and a is None and "numeric" in v.reason


@pytest.mark.parametrize(("joint", "value", "excess"), [(3, 6.683, 0.5), (0, -6.383, 0.2), (5, 7.183, 1.0)])
def test_validate_rejects_out_of_limits_naming_the_joint(joint: int, value: float, excess: float) -> None:
    q = np.zeros(6)
    q[joint] = value
    v, a = validate_target(q, 0.0, 0.0, LIMITS, MAX_AGE)
    assert not v.ok and a is None
    assert f"joint {joint}" in v.reason and "limits" in v.reason
    assert v.magnitude == pytest.approx(excess)


def test_validate_names_the_worst_joint() -> None:
    q = np.zeros(6)
    q[1], q[4] = 6.283, 6.783  # both out; joint 4 by more
    v, _ = validate_target(q, 0.0, 0.0, LIMITS, MAX_AGE)
    assert "joint 4" in v.reason and v.magnitude == pytest.approx(0.6)


def test_validate_rejects_stale_targets() -> None:
    v, a = validate_target(GOOD, t_obs=1.0, now=1.5, limits=LIMITS, max_age_s=MAX_AGE)
    assert not v.ok and a is None and "old" in v.reason
    assert v.magnitude == pytest.approx(0.5)
    # exactly the maximum age is still accepted (exact in binary: 0.25)
    v2, a2 = validate_target(GOOD, t_obs=1.0, now=1.25, limits=LIMITS, max_age_s=0.25)
    assert v2.ok and a2 is not None


def test_validate_rejects_a_non_finite_observation_time() -> None:
    v, a = validate_target(GOOD, t_obs=math.nan, now=1.0, limits=LIMITS, max_age_s=MAX_AGE)
    assert not v.ok and a is None


# --- first-order hold ---------------------------------------------------------------------------


def test_first_order_hold_goal_moves_linearly_over_the_hold_period() -> None:
    q0 = GOOD - 0.1 * np.array([1.0, -1.0, 2.0, 0.5, -0.5, 1.0])  # a step the hold takes in 0.5 s
    p = MinimalPipeline(LIMITS, DT, 0.5, MAX_AGE)  # hold 0.5 s: the fractions below are exact
    p.reset(q0, 1.0)
    g, gv = p.goal(1.0)
    assert np.array_equal(g, q0) and np.array_equal(gv, np.zeros(6))
    assert p.submit(GOOD, t_obs=1.0, now=1.0).ok
    for s in (0.0, 0.25, 0.5, 0.75):
        g, gv = p.goal(1.0 + s * 0.5)
        np.testing.assert_allclose(g, q0 + s * (GOOD - q0), atol=1e-12)
        np.testing.assert_allclose(gv, (GOOD - q0) / 0.5, atol=1e-12)
    for after in (1.5, 2.0, 10.0):
        g, gv = p.goal(after)
        assert np.array_equal(g, GOOD) and np.array_equal(gv, np.zeros(6))


def test_a_jump_stretches_the_hold_to_half_the_velocity_limit() -> None:
    """A target too far for one period is ramped to at half of each joint's velocity limit."""
    p = MinimalPipeline(LIMITS, DT, 0.1, MAX_AGE)
    p.reset(np.zeros(6), 0.0)
    jump = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.5])
    assert p.submit(jump, 0.0, 0.0).ok
    duration = 1.0 / (0.5 * 1.571)  # joint 0 needs the longest
    _, gv = p.goal(0.0)
    assert np.max(np.abs(gv) / LIMITS.velocity_max) == pytest.approx(0.5)
    np.testing.assert_allclose(p.goal(duration / 2)[0], jump / 2, atol=1e-12)
    assert np.array_equal(p.goal(duration + 1e-9)[0], jump)


def test_a_new_target_mid_hold_starts_from_the_current_goal() -> None:
    p = MinimalPipeline(LIMITS, DT, 0.5, MAX_AGE)
    p.reset(np.zeros(6), 0.0)
    step = 0.1 * GOOD  # each joint at most 0.15 rad: no joint asked past half its speed
    p.submit(step, 0.0, 0.0)
    mid, _ = p.goal(0.25)
    np.testing.assert_allclose(mid, 0.5 * step, atol=1e-12)
    new = -step
    p.submit(new, 0.25, 0.25)
    g, gv = p.goal(0.25)
    np.testing.assert_allclose(g, mid, atol=1e-12)  # no jump
    np.testing.assert_allclose(gv, (new - mid) / 0.5, atol=1e-12)
    np.testing.assert_allclose(p.goal(0.75)[0], new, atol=1e-12)


def test_pipeline_holds_the_last_safe_target_when_a_bad_one_arrives() -> None:
    p = _pipeline()
    assert p.submit(GOOD, 0.0, 0.0).ok
    now, bad_at = 0.0, 0.05
    bad = GOOD.copy()
    bad[1] = 9.0  # out of limits
    rejected = []
    for n in range(1, 2501):  # 5 s of servo ticks
        now = n * DT
        if n == round(bad_at / DT):
            before = p.goal(now)[0].copy()
            rejected.append(p.submit(bad, now, now))
            np.testing.assert_array_equal(p.goal(now)[0], before)  # the goal did not move to the bad target
        if n == 100:
            rejected.append(p.submit([math.nan] * 6, now, now))
            rejected.append(p.submit(-GOOD, now - 1.0, now))  # stale
        out = p.step(now)
        assert not out.stop
    assert [v.ok for v in rejected] == [False, False, False]
    np.testing.assert_allclose(p.filter.q, GOOD, atol=1e-6)
    np.testing.assert_allclose(p.filter.dq, 0.0, atol=1e-6)


# --- tracking filter ----------------------------------------------------------------------------

_goal = st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=6, max_size=6)
_segment = st.tuples(_goal, st.integers(1, 150))  # a goal and how many servo ticks it is held


@settings(max_examples=25, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(q0=_goal, segments=st.lists(_segment, min_size=1, max_size=8))
def test_tracking_filter_never_exceeds_velocity_or_acceleration(q0: list[float], segments: list) -> None:
    f = TrackingFilter(LIMITS, np.array(q0), DT)
    vmax, amax = LIMITS.velocity_max, LIMITS.acceleration_max
    for goal, n in segments:
        g = np.array(goal)
        for _ in range(n):
            prev = f.dq.copy()
            f.step(g, np.zeros(6))
            assert np.all(np.abs(f.dq) <= vmax + TOL)
            assert np.all(np.abs(f.ddq) <= amax + TOL)
            assert np.all(np.abs(f.dq - prev) <= amax * DT + TOL)


@settings(max_examples=15, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(targets=st.lists(_goal, min_size=1, max_size=6), ticks_per_target=st.integers(5, 80))
def test_pipeline_setpoints_respect_limits_for_moving_goals(targets: list, ticks_per_target: int) -> None:
    p = _pipeline()
    vmax, amax = LIMITS.velocity_max, LIMITS.acceleration_max
    n = 0
    for tgt in targets:
        assert p.submit(tgt, n * DT, n * DT).ok
        for _ in range(ticks_per_target):
            n += 1
            out = p.step(n * DT)
            assert not out.stop
            assert np.all(np.abs(out.dq) <= vmax + TOL)
            assert np.all(np.abs(out.ddq) <= amax + TOL)
            assert LIMITS.within_position(out.q, tol=TOL)


def _run_to_static_goal(q0: np.ndarray, goal: np.ndarray, steps: int) -> tuple[TrackingFilter, np.ndarray]:
    """Run the filter from rest at q0 toward a fixed goal; returns it and the worst overshoot per joint [rad]."""
    f = TrackingFilter(LIMITS, q0, DT)
    direction = np.sign(goal - q0)
    overshoot = np.zeros(6)
    for n in range(steps):
        f.step(goal, np.zeros(6))
        overshoot = np.maximum(overshoot, (f.q - goal) * direction)
        if n % 50 == 0 and np.array_equal(f.q, goal) and not np.any(f.dq):
            break  # at rest on the goal: it stays there (test_tracking_filter_is_at_rest_on_its_goal)
    return f, overshoot


@settings(max_examples=12, derandomize=True, deadline=None)
@given(q0=_goal, goal=_goal)
def test_tracking_filter_reaches_a_static_goal(q0: list[float], goal: list[float]) -> None:
    # slowest joint: 6 rad at 1.571 rad/s plus ramps is under 4.5 s = 2250 ticks
    f, _ = _run_to_static_goal(np.array(q0), np.array(goal), 2500)
    np.testing.assert_allclose(f.q, goal, atol=1e-6)
    np.testing.assert_allclose(f.dq, 0.0, atol=1e-6)


@pytest.mark.parametrize("distance", [1e-3, 0.05, 0.3, 1.0])
def test_tracking_filter_does_not_overshoot_a_static_goal(distance: float) -> None:
    goal = np.full(6, distance)
    _, overshoot = _run_to_static_goal(np.zeros(6), goal, 2000)
    assert np.all(overshoot <= 1e-6), f"overshoot {overshoot} rad"


def test_a_validated_target_at_the_limit_never_trips_the_last_line_check() -> None:
    p = _pipeline(np.full(6, 5.0))
    assert p.submit(LIMITS.position_max, 0.0, 0.0).ok
    for n in range(1, 2000):
        out = p.step(n * DT)
        assert not out.stop, f"tick {n}: {out.verdicts}, q - max = {out.q - LIMITS.position_max}"


def test_tracking_filter_is_at_rest_on_its_goal() -> None:
    f = TrackingFilter(LIMITS, GOOD, DT)
    for _ in range(10):
        f.step(GOOD, np.zeros(6))
    assert np.array_equal(f.q, GOOD) and np.array_equal(f.dq, np.zeros(6))


# --- stage 5: last-line check -------------------------------------------------------------------


def test_last_line_passes_a_normal_setpoint() -> None:
    p = _pipeline()
    p.submit(GOOD, 0.0, 0.0)
    out = p.step(DT)
    assert not out.stop and out.verdicts == ()
    assert out.q.shape == out.dq.shape == out.ddq.shape == (6,)


def _corrupt(p: MinimalPipeline, q: np.ndarray) -> None:
    """Commit a segment holding q, bypassing the planner (a corrupted or mis-initialized segment)."""
    p.follower.offer(Segment.rest(q, DT, DT, seg_id=99), DT)


def test_last_line_flags_a_setpoint_outside_position_limits() -> None:
    p = _pipeline()
    q = np.zeros(6)
    q[2] = LIMITS.position_max[2] + 0.5
    _corrupt(p, q)
    out = p.step(DT)
    assert out.stop
    assert [v.stage for v in out.verdicts] == ["last_line"]
    assert not out.verdicts[0].ok and "position limits" in out.verdicts[0].reason


def test_last_line_flags_a_non_finite_setpoint() -> None:
    p = _pipeline()
    _corrupt(p, np.array([0.0, 0.0, math.nan, 0.0, 0.0, 0.0]))
    out = p.step(DT)
    assert out.stop and "not finite" in out.verdicts[0].reason


def test_last_line_flags_a_jump_from_the_last_command() -> None:
    """A committed segment that does not continue the last setpoint is refused (continuity)."""
    p = _pipeline()
    assert not p.step(0.0).stop
    _corrupt(p, np.full(6, 0.05))  # 0.05 rad in one tick: far past the velocity limit
    out = p.step(DT)
    assert out.stop and "jumps" in out.verdicts[0].reason


def test_last_line_output_is_a_copy_of_the_committed_segment() -> None:
    p = _pipeline()
    p.submit(GOOD, 0.0, 0.0)
    out = p.step(DT)
    out.q[:] = 99.0
    assert not np.any(p.follower.current.q == 99.0)


# --- limits -------------------------------------------------------------------------------------


def _lim(**kw: object) -> JointLimits:
    args: dict[str, object] = {
        "position_min": -np.ones(6),
        "position_max": np.ones(6),
        "velocity_max": np.ones(6),
        "acceleration_max": np.ones(6),
        "jerk_max": np.ones(6),
    }
    args.update(kw)
    return JointLimits.make(**args)


def test_joint_limits_make_accepts_valid_limits_read_only() -> None:
    lim = _lim()
    assert lim.within_position(np.zeros(6)) and not lim.within_position(np.full(6, 1.5))
    with pytest.raises(ValueError):
        lim.position_max[0] = 5.0


@pytest.mark.parametrize(
    "kw",
    [
        {"position_min": np.full(6, 1.0)},  # min == max
        {"position_min": np.array([0, 0, 2.0, 0, 0, 0])},  # min > max on joint 2
    ],
)
def test_joint_limits_make_rejects_min_not_below_max(kw: dict[str, object]) -> None:
    with pytest.raises(ValueError, match="position_min"):
        _lim(**kw)


@pytest.mark.parametrize(
    "kw",
    [
        {"velocity_max": np.array([1, 1, 0.0, 1, 1, 1])},
        {"velocity_max": -np.ones(6)},
        {"acceleration_max": np.array([1, 1, 1, 1, 1, 0.0])},
        {"acceleration_max": np.array([1, -2.0, 1, 1, 1, 1])},
        {"jerk_max": np.array([1, 1, 1, 0.0, 1, 1])},
    ],
)
def test_joint_limits_make_rejects_non_positive_limits(kw: dict[str, object]) -> None:
    with pytest.raises(ValueError, match="positive"):
        _lim(**kw)


@pytest.mark.parametrize("kw", [{"position_max": np.ones(5)}, {"velocity_max": [1, 1, 1, 1, 1, math.nan]}])
def test_joint_limits_make_rejects_bad_vectors(kw: dict[str, object]) -> None:
    with pytest.raises(ValueError, match="6 finite numbers"):
        _lim(**kw)


@pytest.mark.parametrize("scale", [0.0, -0.5, 1.5])
def test_ur3e_limits_reject_bad_velocity_scale(scale: float) -> None:
    with pytest.raises(ValueError, match="velocity_scale"):
        JointLimits.ur3e(velocity_scale=scale)


def test_ur3e_limits_apply_margin_and_scale() -> None:
    lim = JointLimits.ur3e(position_margin_rad=0.1, velocity_scale=0.5)
    np.testing.assert_allclose(lim.position_max, 2 * np.pi - 0.1)
    np.testing.assert_allclose(lim.velocity_max, np.deg2rad([90, 90, 90, 180, 180, 180]))


def test_a_goal_moving_faster_than_the_limits_never_trips_the_last_line() -> None:
    """Targets that jump far within one hold period make the goal move faster than any joint may:
    the filter must follow at its limits, never command over them (found by a closed-loop run)."""
    p = _pipeline()
    n = 0
    rng = np.random.default_rng(7)
    for _ in range(40):
        tgt = np.clip(rng.normal(0.0, 2.0, 6), LIMITS.position_min, LIMITS.position_max)
        assert p.submit(tgt, n * DT, n * DT).ok
        for _ in range(int(rng.integers(1, 60))):
            n += 1
            out = p.step(n * DT)
            assert not out.stop, out.verdicts
            assert np.all(np.abs(out.dq) <= LIMITS.velocity_max + TOL)
            assert np.all(np.abs(out.ddq) <= LIMITS.acceleration_max + TOL)


def test_a_ramp_of_targets_just_over_the_velocity_limit_never_trips_the_last_line() -> None:
    """The edge a closed-loop run hit: the goal moves a hair faster than the velocity limit while
    the setpoint runs at the limit right behind it."""
    p = _pipeline()
    q = np.array([0.0, 0.0, 0.0, LIMITS.position_min[3] + 0.2, 0.0, 0.0])
    p.reset(q, 0.0)
    step = LIMITS.velocity_max * 1.0005 * 0.1  # one hold period of motion, just over the limit
    n = 0
    for _ in range(20):
        q = q + step * np.array([0, 0, 0, 1, 0, 0])
        assert p.submit(q, n * DT, n * DT).ok
        for _ in range(50):  # targets every 0.1 s, servo at 500 Hz
            n += 1
            out = p.step(n * DT)
            assert not out.stop, out.verdicts
            assert np.all(np.abs(out.dq) <= LIMITS.velocity_max + TOL)


def test_filter_at_its_velocity_limit_behind_a_faster_goal_stays_within_it() -> None:
    """Direct state: a joint at full speed just behind a goal that moves a hair faster. Landing on
    the goal would take the goal's speed, over the limit; the filter must not."""
    f = TrackingFilter(LIMITS, np.zeros(6), DT)
    vmax = LIMITS.velocity_max
    f.dq = vmax.copy()
    gv = vmax + 0.5 * LIMITS.acceleration_max * DT
    goal = f.q + 0.5 * vmax * DT  # within one step at the current speed
    f.step(goal, gv)
    assert np.all(np.abs(f.dq) <= vmax + TOL)
