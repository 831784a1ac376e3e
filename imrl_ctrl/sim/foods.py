"""Food as particles: where they start, how big, what colour, and the cohesion force model.

Each particle is a sphere on 3 slide joints (no rotation): 3-8x faster than free bodies in
MuJoCo 4.0.1 (DESIGN.md). Granular food is frictional spheres, liquids frictionless spheres,
semi-solids cohesive spheres (an attraction added every physics step), a mixture is a liquid
with larger frictional solids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from imrl_ctrl.config import FoodConfig
from imrl_ctrl.sim.bowls import BowlGeometry

# The three beans that make up mixed_beans: black, green, yellow (configs/foods/*_beans.yaml).
_MIXED_BEAN_COLORS = np.array([[0.1, 0.08, 0.08, 1.0], [0.35, 0.6, 0.25, 1.0], [0.9, 0.8, 0.3, 1.0]])


class SceneError(ValueError):
    """A scene cannot be built from these parameters (e.g. a fill too low for any particle)."""


@dataclass(frozen=True)
class ParticleSet:
    """Initial particles in the bowl frame.

    positions_m: (N, 3) [m]; radii_m: (N,) [m]; rgba: (N, 4); friction: (N,); density: (N,) [kg/m^3];
    solid: (N,) bool, True for the solid phase of a mixture. ``volume_each_m3`` is the share of
    the filled bowl volume one particle stands for [m^3].
    """

    positions_m: NDArray[np.float64]
    radii_m: NDArray[np.float64]
    rgba: NDArray[np.float64]
    friction: NDArray[np.float64]
    density: NDArray[np.float64]
    solid: NDArray[np.bool_]
    volume_each_m3: float

    @property
    def count(self) -> int:
        return int(self.radii_m.shape[0])


def place_particles(
    food: FoodConfig, bowl: BowlGeometry, fill_fraction: float, rng: np.random.Generator
) -> ParticleSet:
    """Fill the bowl cavity up to ``fill_fraction`` of its depth with particles on a jittered,
    staggered lattice spaced for the food's particle radius (they settle under gravity before
    the first scoop). A mixture's larger solids take lattice sites chosen at random (no two
    closer than their diameter), and the liquid sites they would overlap are left empty.

    Raises SceneError when the fill is so low that no particle fits.
    """
    if not 0.0 < fill_fraction <= 1.0:
        raise ValueError(f"fill_fraction must lie in (0, 1], got {fill_fraction}")
    if food.empty:  # no food: the arm and the bowl alone
        z = np.zeros(0)
        return ParticleSet(np.zeros((0, 3)), z, np.zeros((0, 4)), z, z, np.zeros(0, dtype=bool), 0.0)
    r = food.particle_radius_m
    pos = _lattice(bowl, r, fill_fraction, rng)
    if pos.shape[0] == 0:
        raise SceneError(
            f"fill_fraction {fill_fraction} of bowl {bowl.config.name!r} is too low for particles of radius "
            f"{r * 1000:.1f} mm; raise the fill"
        )
    solid = np.zeros(pos.shape[0], dtype=bool)
    if food.solids is not None:
        pos, solid = _place_solids(pos, r, food.solids.particle_radius_m, food.solids.fraction, bowl, rng)
    n = pos.shape[0]
    radii = np.full(n, r)
    rgba = np.tile(np.array(food.color_rgba, dtype=float), (n, 1))
    friction = np.full(n, food.friction_resolved)
    density = np.full(n, food.density_resolved)
    if food.solids is not None:
        radii[solid] = food.solids.particle_radius_m
        rgba[solid] = food.solids.color_rgba
        friction[solid] = food.solids.friction
        density[solid] = food.solids.density_kg_m3
    if food.name == "mixed_beans" or food.food_type == "mixed_beans":
        rgba = _MIXED_BEAN_COLORS[rng.integers(0, 3, size=n)]
    shade = rng.uniform(0.9, 1.05, size=(n, 1))  # piece-to-piece colour variation
    rgba[:, :3] = np.clip(rgba[:, :3] * shade, 0.0, 1.0)
    volume_each = bowl.volume_m3 * fill_fraction / n
    return ParticleSet(pos, radii, rgba, friction, density, solid, volume_each)


def _lattice(bowl: BowlGeometry, r: float, fill_fraction: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """Sites (N, 3) [m] for spheres of radius r up to the fill height, odd layers staggered."""
    spacing = 2.0 * r * 1.04
    fill_h = fill_fraction * bowl.config.depth_m
    z0 = bowl.inner_bottom_z_m + r * 1.05
    zs = np.arange(z0, bowl.inner_bottom_z_m + fill_h - 0.2 * r + 1e-12, spacing)
    half = bowl.config.inner_radius_m
    grid = np.arange(-half, half + 1e-12, spacing)
    gx, gy = np.meshgrid(grid, grid, indexing="ij")
    xy = np.stack([gx.ravel(), gy.ravel()], axis=1)
    xy = xy[bowl.inner_boundary_distance(xy) >= r * 1.1]
    layers = [np.zeros((0, 3))]
    for i, z in enumerate(zs):
        pts = xy + (spacing / 2.0) * (i % 2)  # stagger odd layers so they settle into the gaps
        pts = pts[bowl.inner_boundary_distance(pts) >= r * 1.1]
        layers.append(np.column_stack([pts, np.full(pts.shape[0], z)]))
    pos = np.concatenate(layers, axis=0)
    pos[:, :2] += rng.uniform(-0.02, 0.02, size=(pos.shape[0], 2)) * spacing
    return pos


def _place_solids(
    pos: NDArray[np.float64], r: float, r_solid: float, fraction: float, bowl: BowlGeometry, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Turn random lattice sites into solids of radius r_solid (none overlapping another, none
    touching the wall or floor) and drop the liquid sites they overlap. Returns the sites and
    the solid flags."""
    clear_wall = bowl.inner_boundary_distance(pos[:, :2]) >= r_solid * 1.05
    clear_floor = pos[:, 2] >= bowl.inner_bottom_z_m + r_solid * 1.02
    order = rng.permutation(np.flatnonzero(clear_wall & clear_floor))
    target = round(fraction * pos.shape[0])
    chosen: list[int] = []
    for i in order:
        if len(chosen) >= target:
            break
        if chosen and np.min(np.linalg.norm(pos[chosen] - pos[i], axis=1)) < 2.0 * r_solid * 1.02:
            continue
        chosen.append(int(i))
    solid = np.zeros(pos.shape[0], dtype=bool)
    solid[chosen] = True
    keep = solid.copy()
    if chosen:
        near = cKDTree(pos[chosen]).query(pos, k=1)[0]
        keep |= near >= (r + r_solid) * 1.02
    else:
        keep[:] = True
    return pos[keep], solid[keep]


class Cohesion:
    """Pairwise attraction for semi-solid food.

    Two particles whose centres are closer than ``range * (r_i + r_j)`` attract with a force
    ``c * m * g * (1 - s)``, where ``s`` goes linearly from 0 at contact to 1 at the range
    (full strength when they overlap). ``c`` is the food's cohesion in multiples of a
    particle's weight. Forces are equal and opposite (momentum is conserved).
    """

    def __init__(
        self, strength: float, range_factor: float, radii_m: NDArray[np.float64], masses_kg: NDArray[np.float64]
    ):
        self.strength = strength
        self.range_factor = range_factor
        self.radii = radii_m
        self.weight_n = masses_kg * 9.81
        self.cutoff = float(range_factor * 2.0 * radii_m.max()) if radii_m.size else 0.0

    def forces(self, positions_m: NDArray[np.float64], active: NDArray[np.bool_]) -> NDArray[np.float64]:
        """positions_m: (N, 3) [m]; active: (N,) bool. Returns forces (N, 3) [N]."""
        f = np.zeros_like(positions_m)
        if self.strength <= 0.0:
            return f
        idx = np.flatnonzero(active)
        if idx.size < 2:
            return f
        pairs = cKDTree(positions_m[idx]).query_pairs(self.cutoff, output_type="ndarray")
        if pairs.size == 0:
            return f
        i, j = idx[pairs[:, 0]], idx[pairs[:, 1]]
        d = positions_m[j] - positions_m[i]
        dist = np.linalg.norm(d, axis=1)
        contact = self.radii[i] + self.radii[j]
        reach = self.range_factor * contact
        s = np.clip((dist - contact) / (reach - contact), 0.0, 1.0)
        mag = self.strength * np.minimum(self.weight_n[i], self.weight_n[j]) * (1.0 - s)
        mag[dist >= reach] = 0.0
        unit = d / np.maximum(dist, 1e-9)[:, None]
        fij = unit * mag[:, None]
        np.add.at(f, i, fij)
        np.add.at(f, j, -fij)
        return f
