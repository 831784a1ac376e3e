"""The scripted expert in real time: an act() that comes late (its first one plans the whole scoop,
0.17 s on a quiet machine, over 0.6 s on a loaded one) catches up along its plan instead of holding
its first target for good."""

from __future__ import annotations

import numpy as np
import pytest

from imrl_ctrl.config import load_bowl, load_food, load_robot, load_run
from imrl_ctrl.sim.expert import ScriptedExpert
from imrl_ctrl.types import Observation
from imrl_ctrl.ur_session import home_q, scene_geometry, virtual_fill

pytestmark = pytest.mark.sim


def _obs(t: float, q: np.ndarray, priv: object) -> Observation:
    return Observation(t=t, q=q, dq=np.zeros(6), q_history=q[None], frames=None, privileged=priv)


def test_a_late_step_lands_where_steady_steps_would_have() -> None:
    cfg = load_run("default", {"food": "cereal"})
    geo = scene_geometry(cfg, load_bowl(cfg.bowl))
    home = home_q(geo, load_robot())
    priv = virtual_fill(cfg, load_food("cereal"), geo)
    steady, late = ScriptedExpert(0.1, seed=3), ScriptedExpert(0.1, seed=3)
    first = steady.act(_obs(0.0, home, priv))
    assert np.array_equal(late.act(_obs(0.0, home, priv)).q, first.q)
    q = first.q
    for k in range(1, 8):  # every policy period, as in simulated time
        q = steady.act(_obs(0.1 * k, home, priv)).q
    jumped = late.act(_obs(0.7, home, priv)).q  # 0.7 s later in one step
    assert np.abs(q - first.q).max() > 0.4, "the plan moves the arm more than one IK step in 0.7 s"
    np.testing.assert_allclose(jumped, q, atol=1e-9)
