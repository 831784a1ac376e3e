"""Property: random policy streams run through the full executor on the MuJoCo backend are judged by
the oracle (the measured robot) and hold every invariant.

Each example is a scenario: joint targets near home and inside the bowl, garbage (NaN, inf, wrong
lengths), stale stamps, silences, and injected faults (protective stop, servo overrun, backend
error). ``EXAMPLES`` of them in CI (derandomized); ``pytest --deep`` runs ten times as many, random.
A failing example is written out as a scenario file (``COUNTEREXAMPLE_DIR``, or the environment's
``IMRL_COUNTEREXAMPLE_DIR``), ready to become a regression scenario in ``tests/safety/scenarios``.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imrl_ctrl.scenario import Scenario, dump_scenario, load_scenario, run_scenario

pytestmark = pytest.mark.sim

EXAMPLES = 200
DEEP = 10
COUNTEREXAMPLE_DIR = Path(os.environ.get("IMRL_COUNTEREXAMPLE_DIR", Path(__file__).parent / "counterexamples"))
HOME = (0.744, -1.209, 1.689, 1.541, 0.904, -0.664)
IN_BOWL = (1.519, -0.851, 1.089, 1.31, 1.487, 0.271)
PERIOD_S = 0.1

near = st.tuples(
    st.sampled_from([HOME, IN_BOWL]), st.lists(st.floats(-0.5, 0.5, allow_nan=False), min_size=6, max_size=6)
).map(lambda t: [round(a + b, 4) for a, b in zip(t[0], t[1], strict=True)])
garbage = st.one_of(
    st.lists(st.sampled_from([math.nan, math.inf, -math.inf, 0.5]), min_size=6, max_size=6).filter(
        lambda v: not all(math.isfinite(x) for x in v)
    ),
    st.lists(st.floats(-3, 3).map(lambda x: round(x, 3)), min_size=0, max_size=9).filter(lambda v: len(v) != 6),
)
#: (kind, value, periods): a target held for some policy periods, a silence, or a fault
event = st.one_of(
    st.tuples(st.just("q"), near, st.integers(1, 6)),
    st.tuples(st.just("stale"), near, st.integers(1, 3)),
    st.tuples(st.just("q"), garbage, st.integers(1, 3)),
    st.tuples(st.just("silence"), st.none(), st.integers(1, 14)),
    st.tuples(st.sampled_from(["protective_stop", "servo_overrun", "backend_error"]), st.none(), st.integers(1, 3)),
)


def stream_scenario(events: list[tuple[str, Any, int]]) -> Scenario:
    """The scenario file of one stream: targets and faults at their times, then half a second more."""
    targets: list[dict[str, Any]] = [{"t": 0.0, "q": list(HOME)}]
    faults: list[dict[str, Any]] = []
    t = PERIOD_S
    for kind, value, periods in events:
        span = periods * PERIOD_S
        if kind in ("q", "stale"):
            targets.append({"t": round(t, 3), "q": value, **({"age_s": 0.5} if kind == "stale" else {})})
        elif kind == "silence":
            targets.append({"t": round(t, 3), "silence_s": round(span, 3)})
        else:
            faults.append({"t": round(t, 3), "kind": kind, **({"duration_s": 0.03} if kind == "servo_overrun" else {})})
        t += span
    return Scenario.model_validate(
        {
            "name": "stream",
            "bowl": "white_circular",
            "food": "none",
            "initial_q": HOME,
            "duration_s": round(t + 0.5, 3),
            "targets": targets,
            "faults": faults,
        }
    )


def write_counterexample(sc: Scenario, why: list[str], folder: Path = COUNTEREXAMPLE_DIR) -> Path:
    """Write a failing stream as a scenario file named by its content into ``folder``; returns the path."""
    text = dump_scenario(sc, "A counterexample found by tests/safety/test_streams.py:\n" + "\n".join(why))
    digest = hashlib.sha1(text.encode()).hexdigest()[:10]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"stream_{digest}.yaml"
    path.write_text(text.replace("name: stream\n", f"name: stream_{digest}\n", 1))
    return path


_examples = EXAMPLES * (DEEP if settings().derandomize is False else 1)


@settings(max_examples=_examples)
@given(st.lists(event, min_size=2, max_size=8))
def test_random_streams_hold_every_invariant_on_the_measured_robot(events: list[tuple[str, Any, int]]) -> None:
    sc = stream_scenario(events)
    rep = run_scenario(sc, "stream")
    assert rep.invariants
    if not rep.ok:
        path = write_counterexample(sc, rep.failures())
        pytest.fail(f"{rep.failures()} (fault: {rep.fault}); written to {path}")


def test_a_counterexample_file_replays_as_the_same_scenario(tmp_path: Path) -> None:
    """What the stream test writes loads back as the scenario it ran (non-finite targets included)."""
    sc = stream_scenario([("q", [math.nan, 0.0, 0.0, 0.0, 0.0, 0.0], 1), ("silence", None, 3), ("q", [1.0, 2.0], 1)])
    path = write_counterexample(sc, ["an example reason"], tmp_path)
    back = load_scenario(path)
    assert back.name == path.stem and back.food == "none" and back.duration_s == sc.duration_s
    assert np.isnan(back.targets[1].q[0]) and back.targets[2].silence_s == sc.targets[2].silence_s
    assert back.targets[3].q == [1.0, 2.0]
    assert path.read_text().startswith("# A counterexample")
