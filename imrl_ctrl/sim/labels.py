"""Ground-truth labels of a scene for representation learning: food, property, bowl, fullness.

Fullness follows ``policies.geometry.fullness``: the height of the food surface over the bowl's
inner bottom divided by the inner depth. The surface height is read from the particles resting in
the bowl: the 90th percentile of their tops (centre z + radius), so one particle piled on top or
stuck to the spoon does not make a bowl look full.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.sim.bowls import BowlGeometry
from imrl_ctrl.sim.metrics import in_bowl
from imrl_ctrl.sim.scene import World
from policies.geometry import fullness

SURFACE_PERCENTILE = 90.0


@dataclass(frozen=True)
class SceneLabels:
    """food, property, bowl: names (as in configs/); fullness in [0, 1]; fill_fraction: the scene's
    requested fill (of the bowl's volume, before any scoop); particles: food still in the bowl."""

    food: str
    property: str
    bowl: str
    fullness: float
    fill_fraction: float
    particles: int


def surface_height_m(
    positions_m: NDArray[np.float64],
    radii_m: NDArray[np.float64],
    bowl: BowlGeometry,
    bowl_origin_m: NDArray[np.float64],
) -> float:
    """Height of the food surface above the inner bottom [m] (0 when the bowl is empty), from the
    particles still in the world: positions (N, 3) world [m], radii (N,) [m]; bowl origin (3,) [m]."""
    inside = in_bowl(positions_m, radii_m, bowl, bowl_origin_m)
    if not inside.any():
        return 0.0
    tops = positions_m[inside, 2] + radii_m[inside] - bowl_origin_m[2] - bowl.inner_bottom_z_m
    return float(np.percentile(tops, SURFACE_PERCENTILE))


def fullness_of(
    positions_m: NDArray[np.float64],
    radii_m: NDArray[np.float64],
    bowl: BowlGeometry,
    bowl_origin_m: NDArray[np.float64],
) -> float:
    """Fullness in [0, 1] of the particles still in the world (shapes as in ``surface_height_m``);
    what ``scene_labels`` reports, computable from a ``SimPrivileged`` without the World."""
    depth = bowl.rim_height_m - bowl.inner_bottom_z_m
    return fullness(surface_height_m(positions_m, radii_m, bowl, bowl_origin_m), depth)


def food_surface_height_m(world: World) -> float:
    """Height of the food surface above the inner bottom [m] (0 when the bowl is empty)."""
    a = world.active
    return surface_height_m(world.particle_positions()[a], world.particles.radii_m[a], world.bowl, world.bowl_origin_m)


def scene_labels(world: World) -> SceneLabels:
    """The labels of the world as it is now."""
    pos = world.particle_positions()
    inside = in_bowl(pos, world.particles.radii_m, world.bowl, world.bowl_origin_m) & world.active
    depth = world.bowl.rim_height_m - world.bowl.inner_bottom_z_m
    return SceneLabels(
        food=world.scene.food.name,
        property=world.scene.food.property,
        bowl=world.scene.bowl.name,
        fullness=fullness(food_surface_height_m(world), depth),
        fill_fraction=world.scene.fill_fraction,
        particles=int(inside.sum()),
    )
