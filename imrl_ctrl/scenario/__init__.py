"""Safety scenarios: a scripted stream of policy targets and injected faults, run through the full
executor on the MuJoCo backend, judged by an oracle that reads the simulated world.

- ``schema``: the scenario file, its loader and writer;
- ``replay``: the replay policy and the log of what a policy output;
- ``faults``: fault injection into the sim backend;
- ``oracle``: the measured state, from MuJoCo alone (imports nothing from ``safety/``);
- ``invariants``: the checks and the expectations;
- ``runner``: one run and its verdict;
- ``mutants``: deliberately broken layers, and which scenario catches each.

The names below are imported on first use, so that importing ``imrl_ctrl.scenario.oracle`` loads
nothing of ``safety/`` (a test checks it).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from imrl_ctrl.scenario.runner import ScenarioReport, run_scenario
    from imrl_ctrl.scenario.schema import Scenario, dump_scenario, load_scenario

_WHERE = {
    "ScenarioReport": "runner",
    "run_scenario": "runner",
    "Scenario": "schema",
    "dump_scenario": "schema",
    "load_scenario": "schema",
}
__all__ = ["Scenario", "ScenarioReport", "dump_scenario", "load_scenario", "run_scenario"]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'imrl_ctrl.scenario' has no attribute {name!r}")
    return getattr(importlib.import_module(f"imrl_ctrl.scenario.{_WHERE[name]}"), name)
