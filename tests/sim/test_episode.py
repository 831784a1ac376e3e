"""Closed-loop runs in the real MuJoCo world: end to end, determinism, the expert's success."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from imrl_ctrl.cli.run import main
from imrl_ctrl.config import load_bowl, load_food, load_robot, load_run
from imrl_ctrl.episode import run_scoops
from imrl_ctrl.sim.expert import ScriptedExpert
from imrl_ctrl.telemetry import Telemetry

pytestmark = pytest.mark.sim


def _run(food: str, scoops: int, seed: int = 0, fill: float = 0.5, realtime: bool = False):
    cfg = load_run(
        "default", {"food": food, "scoops": scoops, "seed": seed, "fill_fraction": fill, "realtime": realtime}
    )
    tel = Telemetry()
    res = run_scoops(
        cfg, load_bowl(cfg.bowl), load_food(food), load_robot(), ScriptedExpert(0.1, seed), tel, frames=False
    )
    return res, tel


def test_imrl_run_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    rc = main(
        ["--backend", "sim", "--policy", "expert", "--scoops", "1", "--fill", "0.4", "--seed", "1", "--out", str(out)]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "policy expert" in text and "SUR" in text and "AFS" in text
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["metrics"]) >= {"sur", "sfr", "afs", "collision_rate", "scoops"}
    assert summary["metrics"]["scoops"] == 1
    assert summary["executor_state"] == "STOPPED"
    loop = summary["loop"]
    assert loop["ticks"] > 1000 and loop["missed_deadlines"] == 0
    assert {"p50", "p99", "max"} <= set(loop["lateness_ms"])
    assert summary["config"]["run"]["fill_fraction"] == 0.4
    assert summary["config"]["bowl"]["name"] == "white_circular"
    tel = np.load(out / "telemetry.npz")
    assert tel["q_measured"].shape == (loop["ticks"], 6)
    assert np.all(np.diff(tel["t_scheduled"]) > 0)
    png = (out / "contact_sheet.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "scoop" for e in events)


def test_same_seed_same_result() -> None:
    a, ta = _run("water", 1, seed=3, fill=0.3)
    b, tb = _run("water", 1, seed=3, fill=0.3)
    assert [r.as_dict() for r in a.scoops] == [r.as_dict() for r in b.scoops]
    np.testing.assert_array_equal(ta.column("q_measured"), tb.column("q_measured"))
    _, tc = _run("water", 1, seed=4, fill=0.3)
    assert not np.array_equal(ta.column("q_measured"), tc.column("q_measured"))


def test_expert_succeeds_on_the_seen_conditions() -> None:
    """The issue's bar is >= 80% on white_circular x cereal, water, jello; here 2 scoops each."""
    outcomes = []
    for food in ("cereal", "water", "jello"):
        res, _ = _run(food, 2, seed=0)
        assert res.executor_state == "STOPPED", res.fault
        outcomes += [(food, r.outcome) for r in res.scoops]
    successes = sum(o == "success" for _, o in outcomes)
    assert successes >= 5, outcomes


@pytest.mark.slow
def test_expert_reaches_80_percent_over_ten_scoops_per_seen_condition() -> None:
    """The issue's bar at full count (run with --runslow; about 2 minutes here)."""
    total = successes = 0
    for food in ("cereal", "water", "jello"):
        res, _ = _run(food, 10, seed=0)
        total += len(res.scoops)
        successes += sum(r.success for r in res.scoops)
    assert total == 30
    assert successes >= 24, successes
