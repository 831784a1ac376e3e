"""The simulated world as the policy side of a realtime run sees it: the world steps in the servo
process, so reads and changes go there (between scoops), and changes that show in the cameras
(food taken out) are mirrored into this process's copy, which the observer renders from."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.sim.scene import World


class Caller(Protocol):
    def call(self, name: str, *args: Any) -> Any: ...

    def now(self) -> float: ...


class RemoteContactLog:
    def __init__(self, caller: Caller) -> None:
        self._caller = caller
        self._stats: tuple[float, bool] | None = None

    def reset(self) -> None:
        self._caller.call("contact_reset")
        self._stats = None

    def _read(self) -> tuple[float, bool]:
        s = self._caller.call("contact_stats")
        return float(s[0]), bool(s[1])

    @property
    def max_spoon_bowl_force_n(self) -> float:
        return self._read()[0]

    @property
    def arm_contact(self) -> bool:
        return self._read()[1]


class RemoteWorld:
    """What ``run_scoops`` reads and changes of the world, over the servo process's pipe."""

    def __init__(self, mirror: World, caller: Caller) -> None:
        self.mirror = mirror
        self._caller = caller
        self.contact_log = RemoteContactLog(caller)
        self.particles, self.bowl, self.bowl_origin_m = mirror.particles, mirror.bowl, mirror.bowl_origin_m

    @property
    def time(self) -> float:
        """The executor clock, which the servo process keeps the physics on [s]."""
        return self._caller.now()

    @property
    def active(self) -> NDArray[np.bool_]:
        return self.mirror.active.copy()

    def particle_positions(self) -> NDArray[np.float64]:
        return np.asarray(self._caller.call("particle_positions"))

    def particle_velocities(self) -> NDArray[np.float64]:
        return np.asarray(self._caller.call("particle_velocities"))

    def dish_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        p, R = self._caller.call("dish_pose")
        return np.asarray(p), np.asarray(R)

    def remove_particles(self, which: NDArray[np.bool_]) -> int:
        n = int(self._caller.call("remove_particles", np.asarray(which)))
        self.mirror.remove_particles(which)  # the mirror's model hides them too
        return n
