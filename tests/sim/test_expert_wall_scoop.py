"""The scripted expert's wall scoop: for granular food the drag goes on towards the far wall and the
dish tips up there, never nearer the bowl than its planned clearance; other foods scoop as before."""

from __future__ import annotations

import numpy as np
import pytest

from imrl_ctrl.config import load_bowl, load_food, load_robot, load_run
from imrl_ctrl.sim.expert import WALL_SCOOP_CLEARANCE_M, WALL_SCOOP_MAX_M, ScriptedExpert
from imrl_ctrl.sim.planning import spoon_clearance, tip_pose
from imrl_ctrl.types import Observation
from imrl_ctrl.ur_session import home_q, scene_geometry, virtual_fill

pytestmark = pytest.mark.sim


def _plan(food: str, seed: int) -> tuple[ScriptedExpert, object]:
    cfg = load_run("default", {"food": food})
    geo = scene_geometry(cfg, load_bowl(cfg.bowl))
    home = home_q(geo, load_robot())
    priv = virtual_fill(cfg, load_food(food), geo)
    e = ScriptedExpert(0.1, seed=seed)
    e.act(Observation(t=0.0, q=home, dq=np.zeros(6), q_history=home[None], frames=None, privileged=priv))
    return e, priv


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cereal_is_scooped_up_against_the_far_wall_within_the_planned_clearance(seed: int) -> None:
    e, priv = _plan("cereal", seed)
    reach = e.plan_info["wall_scoop_m"]
    assert 0.0 < reach <= WALL_SCOOP_MAX_M + 1e-9
    plan = e._plan
    phases = [w.phase for w in plan]
    assert phases.count("drag") == 2 and phases.count("scoop_up") == 2, phases
    end, at_wall = plan[phases.index("drag")], plan[phases.index("drag") + 1]
    assert np.linalg.norm(at_wall.p[:2] - end.p[:2]) == pytest.approx(reach, abs=1e-9)
    rise = plan[phases.index("scoop_up")]
    # the dish tips up at the wall: planned to -20 deg, of which the handle's rim bound
    # (_handle_safe_pitch) takes some back (to -2 to -6.5 deg in the white bowl)
    assert rise.pitch_rad < at_wall.pitch_rad - np.deg2rad(3.0), "the dish tips up at the wall"
    assert rise.p[2] > at_wall.p[2]
    for w in (at_wall, rise):  # the planned poses at the wall keep the clearance from the bowl
        clear = spoon_clearance(tip_pose(w.p, w.u, w.pitch_rad), priv.bowl, priv.bowl_origin_m, part="dish")
        assert clear >= WALL_SCOOP_CLEARANCE_M - 1e-9, (w.phase, clear)


def test_water_is_scooped_as_before() -> None:
    e, _ = _plan("water", 0)
    assert e.plan_info["wall_scoop_m"] == 0.0
    assert [w.phase for w in e._plan].count("drag") == 1
