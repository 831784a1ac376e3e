"""ReturnHome: after each reset the arm goes home first, then the wrapped policy takes over."""

from __future__ import annotations

import numpy as np
import pytest

from imrl_ctrl.homing import ReturnHome
from imrl_ctrl.types import JointTarget, Observation, frozen_array

HOME = np.array([0.7, -1.2, 1.7, 1.5, 0.9, -0.6])


class _Inner:
    name = "inner"
    needs_frames = True

    def __init__(self) -> None:
        self.resets: list[int | None] = []
        self.seen: list[float] = []

    def reset(self, *, seed: int | None = None) -> None:
        self.resets.append(seed)

    def act(self, obs: Observation) -> JointTarget | None:
        self.seen.append(obs.t)
        return JointTarget(t_obs=obs.t, q=obs.q, phase="inner")


def _obs(t: float, q: np.ndarray, dq: float = 0.0) -> Observation:
    return Observation(t=t, q=frozen_array(q), dq=frozen_array(np.full(6, dq)), q_history=frozen_array(q[None]))


def test_at_home_the_inner_policy_acts_on_the_first_step() -> None:
    inner = _Inner()
    p = ReturnHome(inner, HOME)
    assert p.name == "inner" and p.needs_frames
    p.reset(seed=7)
    target = p.act(_obs(0.0, HOME + 0.005))
    assert target is not None and target.phase == "inner"
    assert inner.resets == [7] and inner.seen == [0.0] and p.homing_steps == 0


def test_away_from_home_it_goes_home_first_then_hands_over_at_rest() -> None:
    inner = _Inner()
    p = ReturnHome(inner, HOME)
    p.reset(seed=3)
    far = HOME + np.array([0.3, 0.0, -0.2, 0.0, 0.1, 0.0])
    t1 = p.act(_obs(0.0, far))
    assert t1 is not None and t1.phase == "home" and np.array_equal(t1.q, HOME) and not t1.done
    t2 = p.act(_obs(0.1, HOME, dq=0.2))  # at home but still moving: keep holding home
    assert t2 is not None and t2.phase == "home" and inner.resets == []
    t3 = p.act(_obs(0.2, HOME))
    assert t3 is not None and t3.phase == "inner" and inner.resets == [3] and inner.seen == [0.2]
    assert p.homing_steps == 2
    p.act(_obs(0.3, far))  # once handed over, the inner policy has the arm until the next reset
    assert inner.seen == [0.2, 0.3]


def test_from_low_in_the_bowl_the_way_home_starts_as_a_translation_of_the_spoon_toward_home() -> None:
    """Where the tip is well below home's, the first targets move the spoon (orientation kept) a
    step toward home's tip; once back at home's height the target is home itself."""
    from imrl_ctrl.homing import EXIT_STEP_M
    from imrl_ctrl.sim.robot import T_TOOL0_TIP, fk_tool0, ik_closest

    T_home = fk_tool0(HOME) @ T_TOOL0_TIP
    T_low = T_home.copy()
    T_low[:3, 3] += [0.03, 0.02, -0.12]
    q_low = ik_closest(T_low, T_TOOL0_TIP, HOME, max_step_rad=1.0)
    p = ReturnHome(_Inner(), HOME)
    p.reset(seed=0)
    t1 = p.act(_obs(0.0, q_low))
    assert t1 is not None and t1.phase == "exit"
    T1 = fk_tool0(np.asarray(t1.q)) @ T_TOOL0_TIP
    np.testing.assert_allclose(T1[:3, :3], T_low[:3, :3], atol=1e-9)  # the orientation is kept
    step = T1[:3, 3] - T_low[:3, 3]
    to_home = T_home[:3, 3] - T_low[:3, 3]
    assert np.linalg.norm(step) == pytest.approx(EXIT_STEP_M, rel=1e-6)
    np.testing.assert_allclose(step / EXIT_STEP_M, to_home / np.linalg.norm(to_home), atol=1e-9)
    # at home's height (the arm got there) the target is home
    T_up = T_low.copy()
    T_up[2, 3] = T_home[2, 3]
    q_up = ik_closest(T_up, T_TOOL0_TIP, q_low, max_step_rad=1.0)
    t2 = p.act(_obs(0.1, q_up))
    assert t2 is not None and t2.phase == "home" and np.array_equal(t2.q, HOME)
    assert p.exit_steps == 1 and p.homing_steps == 2


def test_from_a_high_pose_the_way_home_is_the_joint_move() -> None:
    p = ReturnHome(_Inner(), HOME)
    p.reset(seed=0)
    t = p.act(_obs(0.0, HOME + np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])))  # base turned: same height
    assert t is not None and t.phase == "home" and p.exit_steps == 0
