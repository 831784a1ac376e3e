"""Simulator ground truth handed to privileged policies (the scripted demonstrator) and recorders."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import FoodConfig
from imrl_ctrl.sim.bowls import BowlGeometry


@dataclass(frozen=True)
class SimPrivileged:
    """particles_m: world positions of the food still in the world, shape (N, 3) [m];
    radii_m: (N,) [m]; bowl_origin_m: (3,) world position of the bowl frame [m].
    food_masks: ground-truth target-food masks per camera (``wrist_cam``, ``env_cam``), each (H, W)
    bool, rendered with the frames when the observer was built with ``masks=True``; else None."""

    t: float
    particles_m: NDArray[np.float64]
    radii_m: NDArray[np.float64]
    bowl: BowlGeometry
    bowl_origin_m: NDArray[np.float64]
    food: FoodConfig
    food_masks: dict[str, NDArray[np.bool_]] | None = None
