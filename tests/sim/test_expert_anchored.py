"""The demonstrator that scoops where the anchored policy will: at the anchor and along the heading
that the RGB-D environment camera measures (``expert_anchored``, imrl-record's), so each demo's path
is exactly anchored where training and the runtime put the anchor."""

from __future__ import annotations

import numpy as np
import pytest

from imrl_ctrl.backends.mujoco import SimObserver
from imrl_ctrl.config import load_bowl, load_food, load_robot, load_run
from imrl_ctrl.episode import home_q
from imrl_ctrl.policy_factory import EXPERT_ANCHORED, make_policy
from imrl_ctrl.sim.expert import ScriptedExpert
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.types import Observation
from policies.scene_anchor import heading_fits

pytestmark = pytest.mark.sim


def _first_observation(seed: int) -> Observation:
    world = World(SceneSpec(load_bowl("white_circular"), load_food("cereal"), 0.5, seed, load_run().sim))
    world.robot.teleport(world.data, home_q(world, load_robot()))
    world.settle(0.2)
    observer = SimObserver(world, frames=True, size=128)
    return observer.observe(observer.capture())


def test_the_anchor_following_expert_scoops_at_the_measured_anchor_along_its_heading() -> None:
    obs = _first_observation(seed=2)
    policy, desc = make_policy(EXPERT_ANCHORED, 10.0, 0)
    assert isinstance(policy, ScriptedExpert) and policy.needs_frames and "anchor" in desc
    anchor = policy._measured_anchor(obs)
    assert anchor is not None and anchor.centre_m is not None
    assert heading_fits(anchor.point_m[:2], anchor.heading_rad, anchor.centre_m, anchor.radius_m), (
        "the fresh bowl has room for the drag: the point and heading are chosen so that it fits"
    )
    plan = policy._plan_scoop(obs, obs.privileged)
    assert policy.plan_info["search"] == "anchor"
    point = np.asarray(policy.plan_info["scoop_point_xy_m"])
    assert np.linalg.norm(point - anchor.point_m[:2]) < 0.008  # the operator's 2 mm scatter
    for w in plan[1:]:  # every waypoint after the start faces along the heading, within its 5 deg
        assert abs(np.angle(np.exp(1j * (w.yaw_rad - anchor.heading_rad)))) <= np.deg2rad(5.0) + 1e-9
    descend, drag = (next(w for w in plan if w.phase == p) for p in ("descend", "drag"))
    d = drag.p[:2] - descend.p[:2]
    assert np.linalg.norm(d) > 0.01
    assert np.dot(d / np.linalg.norm(d), [np.cos(drag.yaw_rad), np.sin(drag.yaw_rad)]) > 0.999, "drags ahead"
    # the privileged expert searches on its own and needs no frames
    own = ScriptedExpert(0.1, 0)
    assert not own.needs_frames
    own._plan_scoop(obs, obs.privileged)
    assert own.plan_info["search"] != "anchor"
    no_frames = Observation(t=obs.t, q=obs.q, dq=obs.dq, q_history=obs.q_history, privileged=obs.privileged)
    with pytest.raises(ValueError, match="RGB-D"):
        ScriptedExpert(0.1, 0, follow_anchor=True)._plan_scoop(no_frames, obs.privileged)
