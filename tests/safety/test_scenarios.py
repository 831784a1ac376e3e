"""The safety regression suite: every scenario in tests/safety/scenarios runs through the full
executor with the sim backend, and every invariant (and the scenario's own expectations) holds,
judged by the oracle on the measured robot.

Also: the suite covers what the safety-layer issue asks for, every mutant (a deliberately broken
layer) is killed by the scenario named for it, and bad scenario files are refused with their line
and the reason (exit 2 from ``imrl-safety-check``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from imrl_ctrl.cli.safety_check import main
from imrl_ctrl.config import ConfigError
from imrl_ctrl.scenario import load_scenario, run_scenario
from imrl_ctrl.scenario.mutants import MUTANTS, Mutant

SCENARIOS = sorted((Path(__file__).parent / "scenarios").glob("*.yaml"))

pytestmark = pytest.mark.sim


def test_the_suite_has_at_least_30_scenarios_covering_every_case() -> None:
    assert len(SCENARIOS) >= 30
    names = {p.stem for p in SCENARIOS}
    for needle in (
        "nominal_expert",
        "jump",
        "bowl_wall",
        "below_table",
        "bowl_floor",
        "oscillation",
        "nan",
        "inf",
        "wrong_length",
        "stale",
        "silence",
        "protective_stop",
        "servo_overrun",
        "tilt_while_carrying",
        "joint_limit",
        "wrap",
    ):
        assert any(needle in n for n in names), f"no scenario covers {needle!r}"


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_holds_every_invariant(path: Path) -> None:
    rep = run_scenario(load_scenario(path), str(path))
    broken = [f"{i.name}: worst {i.worst} vs limit {i.limit}" for i in rep.invariants if not i.ok]
    assert rep.ok, f"{rep.name}: {broken + rep.expectations} (fault: {rep.fault})"
    assert rep.invariants, "a report without invariants checks nothing"
    assert any(i.source == "measured" for i in rep.invariants), "the verdict must rest on the measured robot"


@pytest.mark.parametrize("mutant", MUTANTS, ids=[m.name.replace(" ", "_") for m in MUTANTS])
def test_every_mutant_is_killed_by_its_scenario(mutant: Mutant) -> None:
    """A broken layer fails the scenario named for it (which the real layer passes, above); the
    full hunt over every scenario is ``imrl-safety-check tests/safety/scenarios --mutants``."""
    assert mutant.try_first, f"{mutant.name}: names no scenario to kill it"
    path = Path(__file__).parent / "scenarios" / f"{mutant.try_first[0]}.yaml"
    rep = run_scenario(load_scenario(path), str(path), mutation=mutant.mutation)
    assert not rep.ok, f"{mutant.name} survived {path.stem}: the scenario no longer catches it"
    assert rep.mutant == mutant.name


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    return p


GOOD = """name: ok
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 0.5
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
"""


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        (GOOD.replace("duration_s: 0.5", "duration_s: -1"), 4, "duration_s"),
        (GOOD.replace("bowl: white_circular", "bowl: no_such_bowl"), 2, "unknown bowl"),
        (GOOD + "  - {t: 1.0, q: [0, 0, 0, 0, 0, 0], silence_s: 1.0}\n", 7, "exactly one of"),
        (GOOD + "  - {t: 1.0, speed: 3}\n", 7, "unknown key"),
        (GOOD + "faults:\n  - {t: 0.2, kind: servo_overrun}\n", 8, "duration_s"),
        (GOOD + "faults:\n  - {t: 0.2, kind: meteor}\n", 8, "kind"),
        (GOOD.replace("initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]", "initial_q: [0, 0]"), 3, "initial_q"),
        (GOOD + "  - {t: 0.1\n", None, "not valid YAML"),
        ("- just\n- a list\n", 1, "mapping"),
    ],
)
def test_a_bad_scenario_names_its_line_and_the_reason(tmp_path: Path, text: str, line: int | None, words: str) -> None:
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert words in msg, msg
    if line is not None:
        assert f"line {line}:" in msg, msg


def test_cli_exit_codes_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ok = _write(tmp_path, GOOD)
    out = tmp_path / "report.json"
    assert main([str(ok), "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["failed"] == 0 and rep["scenarios"][0]["ok"] is True
    assert {i["name"] for i in rep["scenarios"][0]["invariants"]} >= {
        "no non-finite command",
        "velocity within limits [fraction of limit]",
        "jerk within limits [fraction of limit]",
        "no arm contact with bowl or table [contacts]",
        "spoon contact force on bowl and table [N]",
        "measured spoon clearance to bowl and table [m]",
        "measured arm clearance to bowl and table [m]",
        "measured tilt of a dish that may carry food, carry zone [deg]",
    }
    assert rep["scenarios"][0]["measured"]["steps"] > 0 and "tracking_envelope" in rep["scenarios"][0]
    table = out.with_suffix(".md").read_text()
    assert "| ok | pass |" in table and "spoon measured [mm]" in table
    # an expectation that cannot hold makes the run fail: exit 1
    failing = tmp_path / "fails.yaml"
    failing.write_text(GOOD + "expect:\n  final_state: FAULTED\n")
    assert main([str(failing)]) == 1
    assert "EXPECTATION expected final state FAULTED" in capsys.readouterr().out
    # a bad file: exit 2, nothing run
    bad = _write(tmp_path, GOOD.replace("duration_s: 0.5", "duration_s: nope"))
    assert main([str(ok), str(bad)]) == 2
    assert "line 4" in capsys.readouterr().err
    assert main([str(tmp_path / "missing.yaml")]) == 2


def test_mutants_that_survive_fail_the_run(tmp_path: Path) -> None:
    """With ``--mutants`` every broken layer is reported, and a suite that lets one survive (a
    single scenario that only holds still) exits 1."""
    ok = _write(tmp_path, GOOD)
    out = tmp_path / "report.json"
    assert main([str(ok), "--mutants", "--json", str(out)]) == 1
    rep = json.loads(out.read_text())
    assert [m["name"] for m in rep["mutants"]] == [m.name for m in MUTANTS]
    assert all(set(m) >= {"name", "killed", "killed_by"} for m in rep["mutants"])
    survivors = [m for m in rep["mutants"] if not m["killed"]]
    assert survivors and all(m["killed_by"] is None for m in survivors)
    assert "| mutant | killed |" in out.with_suffix(".md").read_text()


def test_an_expectation_on_the_commands_sent_can_fail() -> None:
    """``expect.max_commands`` (issue_example_verbatim: nothing commanded) is checked: a scenario that
    does command the robot fails it, and the same scenario without it passes."""
    sc = load_scenario(Path(__file__).parent / "scenarios" / "hold_home.yaml")
    assert run_scenario(sc, "hold_home").ok
    strict = sc.model_copy(update={"expect": sc.expect.model_copy(update={"max_commands": 0})})
    rep = run_scenario(strict, "hold_home")
    assert not rep.ok and any("at most 0 servo commands" in e for e in rep.expectations), rep.expectations
