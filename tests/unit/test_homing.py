"""ReturnHome: after each reset the arm goes home first, then the wrapped policy takes over."""

from __future__ import annotations

import numpy as np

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
