"""Ground-truth labels of a scene for representation learning: food, property, bowl, fullness.

Fullness follows ``policies.geometry.fullness``: the height of the food surface over the bowl's
inner bottom divided by the inner depth. The surface height is the mean, over the bowl's floor,
of the food's top: the floor is cut into square cells one particle diameter wide; a cell's height
is the highest particle top (centre z + radius) above it, 0 where it holds no food. A scooped hole
lowers it, one particle piled on top barely moves it, and food carried in the spoon above the rim
does not count. (A percentile of particle tops was tried first: it sticks to the height of one
particle layer and so took only a few distinct values over a range of fills.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.sim.bowls import BowlGeometry
from imrl_ctrl.sim.metrics import in_bowl
from imrl_ctrl.sim.scene import World
from policies.geometry import fullness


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
    local = positions_m - bowl_origin_m
    inside = in_bowl(positions_m, radii_m, bowl, bowl_origin_m) & (local[:, 2] < bowl.rim_height_m)
    if not inside.any():
        return 0.0
    cell = 2.0 * float(np.median(radii_m[inside]))
    half = bowl.config.inner_diameter_m / 2.0
    n = max(1, int(np.ceil(2.0 * half / cell)))
    centres = -half + cell * (np.arange(n) + 0.5)
    gx, gy = np.meshgrid(centres, centres, indexing="ij")
    floor = bowl.inside_inner_xy(np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(n, n)
    ij = np.clip(np.floor((local[inside, :2] + half) / cell).astype(int), 0, n - 1)
    tops = local[inside, 2] + radii_m[inside] - bowl.inner_bottom_z_m
    height = np.zeros((n, n))
    np.maximum.at(height, (ij[:, 0], ij[:, 1]), tops)
    return float(height[floor].mean()) if floor.any() else 0.0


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


def scene_labels(world: World) -> SceneLabels:
    """The labels of the world as it is now."""
    a = world.active
    pos, radii = world.particle_positions()[a], world.particles.radii_m[a]
    return SceneLabels(
        food=world.scene.food.name,
        property=world.scene.food.property,
        bowl=world.scene.bowl.name,
        fullness=fullness_of(pos, radii, world.bowl, world.bowl_origin_m),
        fill_fraction=world.scene.fill_fraction,
        particles=int(in_bowl(pos, radii, world.bowl, world.bowl_origin_m).sum()),
    )
