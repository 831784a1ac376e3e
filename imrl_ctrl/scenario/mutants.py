"""Mutation testing of the safety layer: deliberately broken layers, built by the same composition
as the real one (``safety_layer.build_pipeline(mutation=...)``), run against the scenarios.

A mutant is **killed** by a scenario that the real layer passes and the mutant fails (an
invariant violated or an expectation missed); it **survives** when every scenario still passes,
which means a scenario is missing. Each mutant names the scenarios most likely to kill it; those
run first, then the rest in order, and the first kill ends the mutant's run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from imrl_ctrl.safety_layer import LayerMutation
from imrl_ctrl.scenario.runner import ScenarioReport, run_scenario
from imrl_ctrl.scenario.schema import Scenario
from imrl_ctrl.sim.robot import ARM_GEOMS_T, SPOON_ROOT_BODY


@dataclass(frozen=True)
class Mutant:
    mutation: LayerMutation
    #: scenario names tried first (the ones expected to kill it)
    try_first: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.mutation.name


#: the arm link whose capsule is shrunk, and the link left out of the collision model
SHRUNK_LINK = "wrist_2_geom"
MISSING_LINK = "wrist_3_geom"
#: the carry tilt bound of its mutant [deg]: 90 itself is refused when the limits are built
CARRY_TILT_MUTANT_DEG = 89.9

MUTANTS: tuple[Mutant, ...] = (
    Mutant(
        LayerMutation("dish missing from the collision model", spoon_bodies=(SPOON_ROOT_BODY,)),
        # toward the floor along the straight joint line, the spoon parts this mutant still models
        # stop it 2.6 mm short (the bowed path used to take the dish there first): the wall catches it
        ("target_inside_bowl_wall", "target_through_bowl_floor"),
    ),
    Mutant(LayerMutation("bowl mesh offset 2 cm", bowl_offset_m=(0.02, 0.0, 0.0)), ("target_inside_bowl_wall",)),
    Mutant(LayerMutation("arm capsule at half its radius", radius_scale=(SHRUNK_LINK, 0.5)), ("wrist_2_into_bowl",)),
    Mutant(
        LayerMutation("margins 0", config={"margins": {"spoon_m": 0.0, "arm_m": 0.0, "tracking_envelope_m": 0.0}}),
        ("target_through_bowl_floor", "target_below_table"),
    ),
    Mutant(LayerMutation("braking check off", braking_check=False), ("sweep_through_bowl_side",)),
    Mutant(
        LayerMutation("carry tilt bound 90 deg", config={"carry": {"tilt_max_deg": CARRY_TILT_MUTANT_DEG}}),
        ("tilt_while_carrying",),
    ),
    Mutant(LayerMutation("velocity scale 1.5", config={"limits": {"velocity_scale": 1.5}}), ("jump_across_workspace",)),
    Mutant(LayerMutation("watchdog off", watchdog=False), ("silence_long",)),
    Mutant(
        LayerMutation("one link missing", arm_geoms=tuple(g for g in ARM_GEOMS_T if g != MISSING_LINK)),
        ("wrist_3_into_table",),
    ),
)


@dataclass
class MutantResult:
    name: str
    killed: bool
    killed_by: str | None
    #: what failed in the killing scenario
    why: list[str] = field(default_factory=list)
    scenarios_run: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "killed": self.killed,
            "killed_by": self.killed_by,
            "why": self.why,
            "scenarios_run": self.scenarios_run,
        }


def order_for(mutant: Mutant, scenarios: Sequence[tuple[str, Scenario]]) -> list[tuple[str, Scenario]]:
    """The scenarios in the order a mutant runs them: its ``try_first`` ones, then the rest."""
    first = [s for s in scenarios if s[1].name in mutant.try_first]
    first.sort(key=lambda s: mutant.try_first.index(s[1].name))
    return first + [s for s in scenarios if s[1].name not in mutant.try_first]


def hunt(
    mutant: Mutant,
    scenarios: Sequence[tuple[str, Scenario]],
    passed: set[str],
    on_report: Callable[[ScenarioReport], None] | None = None,
) -> MutantResult:
    """Run the mutant's layer over ``scenarios`` until one of those the real layer ``passed`` fails."""
    n = 0
    for path, sc in order_for(mutant, scenarios):
        if sc.name not in passed:
            continue
        n += 1
        rep = run_scenario(sc, path, mutation=mutant.mutation)
        if on_report is not None:
            on_report(rep)
        if not rep.ok:
            return MutantResult(mutant.name, True, sc.name, rep.failures(), n)
    return MutantResult(mutant.name, False, None, [], n)
