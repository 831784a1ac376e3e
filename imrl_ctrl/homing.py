"""Every scoop starts from home: a Policy wrapper that first brings the arm back to the home pose.

After a scoop the spoon is held where the policy left it (lifted over the bowl); on a real robot it
would now feed the person and come back. ``ReturnHome`` stands for that return: after each
``reset`` it sends the home pose as its target (the safety layer time-parameterizes and certifies
the motion, as for any target) until the arm is there and at rest, then resets the wrapped policy
and hands every later observation to it. When a scoop starts at home already (the first scoop of
a run), the hand-over happens on the first step, so the wrapped policy sees exactly what it would
have seen without the wrapper.

Where the scoop left the spoon low (inside the bowl: a scoop that ran out of time, or that the
layer stopped by the rim), the way home starts as a straight line of the tip toward home's tip
(up, and away from the walls toward the bowl's middle, above which home is): targets a step ahead
of the tip with the spoon's orientation kept (a translation: every point of the spoon moves alike),
until the tip is back at home's height. A joint-space move from
there swings the handle into the rim, the layer brakes it within its margin, and no later target
toward home gets certified: the arm stayed there for every later scoop of a meal.

Learned policies are trained on demonstrations that start at home; the scripted demonstrator plans
from wherever it starts, and starts from home too.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.sim.planning import tip_params
from imrl_ctrl.sim.robot import T_TOOL0_TIP, IKError, fk_tool0, ik_closest
from imrl_ctrl.types import JointTarget, Observation, Policy, frozen_array

#: home is reached when every joint is this close to it [rad] ...
HOME_TOLERANCE_RAD = 0.01
#: ... and moves slower than this [rad/s]
HOME_REST_RAD_S = 0.05
#: the way home starts with the tip's straight line where the tip is this much lower than at home [m] ...
EXIT_BELOW_HOME_M = 0.03
#: ... each target this far along it from the measured tip (a carrot: the layer times the motion) [m]
EXIT_STEP_M = 0.01
#: ... until the tip is this near home's height [m]
EXIT_DONE_BELOW_HOME_M = 0.005
#: the exit's IK stays on the arm's branch: no joint further than this from the last target [rad]
EXIT_MAX_IK_STEP_RAD = 0.4


class ReturnHome:
    """Wraps ``inner``: after each reset, go to ``home_q`` (6,) [rad], then let ``inner`` act."""

    def __init__(self, inner: Policy, home_q: NDArray[np.float64]) -> None:
        self.inner = inner
        self.home_q = frozen_array(home_q, (6,))
        self.name = inner.name
        self.needs_frames = inner.needs_frames
        self._home_tip = tip_params(np.asarray(home_q, dtype=np.float64))
        self._homing = True
        self._seed: int | None = None
        self.homing_steps = 0
        self.exit_steps = 0
        self._exit: NDArray[np.float64] | None = None  # T_base_tip where the exit began (its rotation is kept)
        self._exit_q: NDArray[np.float64] | None = None

    def reset(self, *, seed: int | None = None) -> None:
        self._homing = True
        self._seed = seed
        self.homing_steps = 0
        self.exit_steps = 0
        self._exit = None
        self._exit_q = None

    def act(self, obs: Observation) -> JointTarget | None:
        if self._homing:
            at_home = np.abs(obs.q - self.home_q).max() <= HOME_TOLERANCE_RAD
            if not (at_home and np.abs(obs.dq).max() <= HOME_REST_RAD_S):
                if self.homing_steps == 0:
                    self._start_exit(np.asarray(obs.q, dtype=np.float64))
                self.homing_steps += 1
                q_exit = self._exit_target(np.asarray(obs.q, dtype=np.float64))
                if q_exit is not None:
                    self.exit_steps += 1
                    return JointTarget(t_obs=obs.t, q=frozen_array(q_exit, (6,)), phase="exit")
                return JointTarget(t_obs=obs.t, q=self.home_q, phase="home")
            self._homing = False
            self.inner.reset(seed=self._seed)
        return self.inner.act(obs)

    def _start_exit(self, q: NDArray[np.float64]) -> None:
        """Where the tip is low, the exit translates the spoon, its orientation kept as it is here."""
        T = fk_tool0(q) @ T_TOOL0_TIP
        if T[2, 3] < self._home_tip[2] - EXIT_BELOW_HOME_M:
            self._exit, self._exit_q = T, q

    def _exit_target(self, q: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The next target of the exit, or None once the tip is at home's height (or the exit is out
        of reach): then the target is home."""
        if self._exit is None or self._exit_q is None:
            return None
        here = tip_params(q)[:3]
        if here[2] >= self._home_tip[2] - EXIT_DONE_BELOW_HOME_M:
            self._exit = None
            return None
        T = self._exit.copy()
        to_home = self._home_tip[:3] - here
        dist = float(np.linalg.norm(to_home))
        T[:3, 3] = here + to_home * min(1.0, EXIT_STEP_M / max(dist, 1e-9))
        try:
            self._exit_q = ik_closest(T, T_TOOL0_TIP, self._exit_q, EXIT_MAX_IK_STEP_RAD)
        except IKError:
            self._exit = None
            return None
        return self._exit_q

    @property
    def plan_info(self) -> Any:
        return getattr(self.inner, "plan_info", None)
