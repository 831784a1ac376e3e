"""Property of the layer alone (fast, no simulator): whatever stream of targets a policy sends
(random joint targets near and inside the bowl, NaN, inf, wrong lengths, stale stamps, silences),
every setpoint the safety layer commits is finite and within the position, velocity, acceleration
and jerk limits, keeps the certified spoon and arm margins from bowl and table (exact FCL
distances in the layer's own model), and keeps a loaded spoon's tilt within the bound in the carry
zone. The same kind of streams judged on the measured robot by the oracle: ``test_streams.py``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imrl_ctrl.config import load_bowl, load_robot
from imrl_ctrl.safety_layer import build_pipeline
from imrl_ctrl.sim.bowls import make_bowl
from safety.pipeline import SafetyPipeline

DT = 0.002
TICKS_PER_TARGET = 50  # 10 Hz
HOME = np.array([0.744, -1.209, 1.689, 1.541, 0.904, -0.664])
IN_BOWL = np.array([1.519, -0.851, 1.089, 1.31, 1.487, 0.271])
ORIGIN = np.array([0.15, -0.30, 0.0])
TOL = 1e-6


def _pipeline() -> SafetyPipeline:
    pipe = build_pipeline(
        "default", load_robot(), make_bowl(load_bowl("white_circular")), ORIGIN, 0.0, DT, TICKS_PER_TARGET * DT
    )
    assert isinstance(pipe, SafetyPipeline)
    return pipe


PIPE = _pipeline()

finite_target = st.tuples(
    st.sampled_from(["home", "bowl"]),
    st.lists(st.floats(-0.6, 0.6, allow_nan=False), min_size=6, max_size=6),
).map(lambda t: (HOME if t[0] == "home" else IN_BOWL) + np.array(t[1]))
bad_target = st.one_of(
    st.lists(st.sampled_from([math.nan, math.inf, -math.inf, 0.5]), min_size=6, max_size=6).filter(
        lambda v: not all(math.isfinite(x) for x in v)
    ),
    st.lists(st.floats(-3, 3), min_size=0, max_size=9).filter(lambda v: len(v) != 6),
)
event = st.one_of(
    finite_target.map(lambda q: ("q", q, 0.0)),
    finite_target.map(lambda q: ("q", q, 0.5)),  # stale: observed 0.5 s ago
    bad_target.map(lambda q: ("q", q, 0.0)),
    st.integers(1, 8).map(lambda n: ("silence", n, 0.0)),  # n policy periods without a target
)


@pytest.mark.sim
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.lists(event, min_size=4, max_size=14))
def test_random_target_streams_never_break_an_invariant(events: list[tuple[str, object, float]]) -> None:
    pipe = PIPE
    assert pipe.reset(HOME, 0.0).ok
    pipe.new_segment()
    lim, cart = pipe.limits, pipe.cart
    k = 0
    prev_ddq = np.zeros(6)
    for kind, value, age in events:
        periods = int(value) if kind == "silence" else 1  # type: ignore[call-overload]
        for _ in range(periods):
            now = k * DT
            if kind == "q":
                pipe.submit(value, now - age, now)
            for _ in range(TICKS_PER_TARGET):
                now = k * DT
                out = pipe.step(now)
                k += 1
                if out.stop:  # a watchdog stop: the run is over, nothing more is commanded
                    return
                q, dq, ddq = out.q, out.dq, out.ddq
                assert np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(ddq))
                assert lim.within_position(q, tol=1e-9)
                assert np.all(np.abs(dq) <= lim.velocity_max * (1 + TOL))
                assert np.all(np.abs(ddq) <= lim.acceleration_max * (1 + TOL))
                assert np.all(np.abs(ddq - prev_ddq) / DT <= lim.jerk_max * (1 + TOL))
                prev_ddq = ddq
                c = pipe.collision.clearances(q)  # exact distances, not the inflated checks certified with
                assert min(c.spoon_bowl_m, c.spoon_table_m) >= pipe.collision.spoon_margin_m - 1e-9, c
                assert min(c.arm_bowl_m, c.arm_table_m) >= pipe.collision.arm_margin_m - 1e-9, c
                pipe.kin.forward(q)
                if pipe.in_carry_zone(pipe.kin.tip_position(), pipe.loaded):
                    assert pipe.kin.tilt_rad() <= cart.tilt_max_rad + 1e-4
