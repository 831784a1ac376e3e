"""Every scoop starts from home: a Policy wrapper that first brings the arm back to the home pose.

After a scoop the spoon is held where the policy left it (lifted over the bowl); on a real robot it
would now feed the person and come back. ``ReturnHome`` stands for that return: after each
``reset`` it sends the home pose as its target (the safety layer time-parameterizes and certifies
the motion, as for any target) until the arm is there and at rest, then resets the wrapped policy
and hands every later observation to it. When a scoop starts at home already (the first scoop of
a run), the hand-over happens on the first step, so the wrapped policy sees exactly what it would
have seen without the wrapper.

Learned policies are trained on demonstrations that start at home; the scripted demonstrator plans
from wherever it starts, and starts from home too.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.types import JointTarget, Observation, Policy, frozen_array

#: home is reached when every joint is this close to it [rad] ...
HOME_TOLERANCE_RAD = 0.01
#: ... and moves slower than this [rad/s]
HOME_REST_RAD_S = 0.05


class ReturnHome:
    """Wraps ``inner``: after each reset, go to ``home_q`` (6,) [rad], then let ``inner`` act."""

    def __init__(self, inner: Policy, home_q: NDArray[np.float64]) -> None:
        self.inner = inner
        self.home_q = frozen_array(home_q, (6,))
        self.name = inner.name
        self.needs_frames = inner.needs_frames
        self._homing = True
        self._seed: int | None = None
        self.homing_steps = 0

    def reset(self, *, seed: int | None = None) -> None:
        self._homing = True
        self._seed = seed
        self.homing_steps = 0

    def act(self, obs: Observation) -> JointTarget | None:
        if self._homing:
            at_home = np.abs(obs.q - self.home_q).max() <= HOME_TOLERANCE_RAD
            if not (at_home and np.abs(obs.dq).max() <= HOME_REST_RAD_S):
                self.homing_steps += 1
                return JointTarget(t_obs=obs.t, q=self.home_q, phase="home")
            self._homing = False
            self.inner.reset(seed=self._seed)
        return self.inner.act(obs)

    @property
    def plan_info(self) -> Any:
        return getattr(self.inner, "plan_info", None)
