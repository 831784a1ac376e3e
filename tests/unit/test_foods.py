"""Food particles: placement in the bowl cavity, mixtures and colours, and the cohesion forces."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from imrl_ctrl.config import available, load_bowl, load_food
from imrl_ctrl.sim.bowls import BowlGeometry, make_bowl
from imrl_ctrl.sim.foods import Cohesion, ParticleSet, place_particles

BOWLS = available("bowls")


@functools.cache
def _bowl(name: str = "white_circular") -> BowlGeometry:
    return make_bowl(load_bowl(name))


def _place(food: str = "cereal", bowl: str = "white_circular", fill: float = 0.5, seed: int = 0) -> ParticleSet:
    return place_particles(load_food(food), _bowl(bowl), fill, np.random.default_rng(seed))


# --- placement ----------------------------------------------------------------------------------


def test_placement_is_deterministic_for_a_seed() -> None:
    a, b = _place("soup", seed=3), _place("soup", seed=3)
    for field in ("positions_m", "radii_m", "rgba", "friction", "density", "solid"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.volume_each_m3 == b.volume_each_m3


def test_placement_differs_for_another_seed() -> None:
    a, b = _place(seed=0), _place(seed=1)
    assert a.count == b.count  # the lattice is the same; only the jitter and shades differ
    assert not np.array_equal(a.positions_m, b.positions_m)
    assert not np.array_equal(a.rgba, b.rgba)


@pytest.mark.parametrize("bowl", BOWLS)
@pytest.mark.parametrize(("food", "fill"), [("cereal", 0.9), ("soup", 0.6), ("rice", 0.3)])
def test_every_particle_lies_inside_the_cavity(bowl: str, food: str, fill: float) -> None:
    geo = _bowl(bowl)
    ps = _place(food, bowl, fill)
    assert ps.count > 0
    p, r = ps.positions_m, ps.radii_m
    assert geo.inside_cavity(p).all()
    assert np.all(geo.inner_boundary_distance(p[:, :2]) >= r)  # the whole sphere clears the wall
    assert np.all(p[:, 2] - r >= geo.inner_bottom_z_m)  # and the floor
    assert np.all(p[:, 2] + r <= geo.rim_height_m)  # and stays below the rim
    assert np.all(p[:, 2] <= geo.inner_bottom_z_m + fill * geo.config.depth_m)  # centres within the fill


def test_more_fill_gives_more_particles() -> None:
    counts = [_place(fill=f).count for f in (0.3, 0.5, 0.7, 0.9)]
    assert counts == sorted(counts) and len(set(counts)) == 4


def test_volume_each_shares_the_filled_volume() -> None:
    ps = _place(fill=0.5)
    assert ps.volume_each_m3 * ps.count == pytest.approx(0.5 * _bowl().volume_m3)


@pytest.mark.parametrize("fill", [0.01, 0.05])
def test_too_low_fill_raises(fill: float) -> None:
    with pytest.raises(ValueError, match="too low"):
        _place(fill=fill)


@pytest.mark.parametrize("fill", [0.0, -0.1, 1.5])
def test_fill_outside_unit_interval_raises(fill: float) -> None:
    with pytest.raises(ValueError, match="fill_fraction"):
        _place(fill=fill)


def test_single_phase_food_properties() -> None:
    food = load_food("cereal")
    ps = _place("cereal")
    assert not ps.solid.any()
    assert np.all(ps.radii_m == food.particle_radius_m)
    assert np.all(ps.friction == food.friction_resolved) and np.all(ps.density == food.density_resolved)
    # colour: the food's colour times a shade in [0.9, 1.05], alpha untouched
    base = np.array(food.color_rgba)
    ratio = ps.rgba[:, :3] / base[:3]
    assert np.all(ratio >= 0.9 - 1e-12) and np.all(ratio <= 1.05 + 1e-12)
    assert np.all(ps.rgba[:, 3] == base[3])


def test_mixture_has_solid_particles_with_the_solid_radius() -> None:
    food = load_food("soup")
    assert food.solids is not None
    ps = _place("soup", fill=0.8)
    solid = ps.solid
    assert 0.05 < solid.mean() < 0.4  # fraction 0.2 of a few hundred particles
    assert np.all(ps.radii_m[solid] == food.solids.particle_radius_m)
    assert np.all(ps.radii_m[~solid] == food.particle_radius_m)
    assert np.all(ps.friction[solid] == food.solids.friction)
    assert np.all(ps.density[solid] == food.solids.density_kg_m3)
    assert np.all(ps.friction[~solid] == food.friction_resolved)
    assert np.all(ps.rgba[solid, 3] == food.solids.color_rgba[3])
    assert np.all(ps.rgba[~solid, 3] == food.color_rgba[3])


def test_mixed_beans_have_three_colour_families() -> None:
    beans = [np.array(load_food(n).color_rgba) for n in ("black_beans", "green_beans", "yellow_beans")]
    ps = _place("mixed_beans", fill=0.6)
    rgb = ps.rgba[:, :3]
    # each particle is one bean colour times a shade in [0.9, 1.05]
    families = []
    for c in rgb:
        ratios = [c / b[:3] for b in beans]
        fits = [bool(np.all(r >= 0.9 - 1e-9) and np.all(r <= 1.05 + 1e-9) and np.ptp(r) < 1e-9) for r in ratios]
        assert sum(fits) == 1, f"colour {c} is not one shaded bean colour"
        families.append(fits.index(True))
    counts = np.bincount(families, minlength=3)
    assert np.all(counts > 0.15 * ps.count), counts  # all three present, roughly evenly


# --- cohesion -----------------------------------------------------------------------------------

RADIUS, MASS, C, RANGE = 0.005, 0.001, 1.5, 1.3
W = MASS * 9.81


def _cohesion(n: int, strength: float = C, radii: np.ndarray | None = None) -> Cohesion:
    r = np.full(n, RADIUS) if radii is None else radii
    return Cohesion(strength, RANGE, r, np.full(n, MASS))


def _pair(dist: float) -> np.ndarray:
    return np.array([[0.0, 0.0, 0.0], [dist, 0.0, 0.0]])


def test_two_particles_attract_with_the_linear_falloff() -> None:
    contact = 2 * RADIUS
    dist = contact + 0.5 * (RANGE - 1.0) * contact  # halfway from contact to the range
    f = _cohesion(2).forces(_pair(dist), np.ones(2, dtype=bool))
    assert f[0, 0] > 0 and f[1, 0] < 0  # each pulled toward the other
    np.testing.assert_allclose(f[0], [0.5 * C * W, 0.0, 0.0], rtol=1e-9)
    np.testing.assert_allclose(f[0], -f[1], atol=0)


def test_overlapping_particles_get_full_strength() -> None:
    f = _cohesion(2).forces(_pair(1.5 * RADIUS), np.ones(2, dtype=bool))
    assert f[0, 0] == pytest.approx(C * W)


@pytest.mark.parametrize("dist", [RANGE * 2 * RADIUS, RANGE * 2 * RADIUS + 1e-4, 0.05])
def test_no_force_beyond_the_cutoff(dist: float) -> None:
    f = _cohesion(2).forces(_pair(dist), np.ones(2, dtype=bool))
    assert np.all(f == 0.0)


def test_small_pair_uses_its_own_range_not_the_largest_radius() -> None:
    radii = np.array([RADIUS, RADIUS, 2 * RADIUS])  # the big particle sets the search cutoff
    pos = np.array([[0.0, 0.0, 0.0], [RANGE * 2 * RADIUS + 1e-4, 0.0, 0.0], [1.0, 1.0, 1.0]])
    f = _cohesion(3, radii=radii).forces(pos, np.ones(3, dtype=bool))
    assert np.all(f == 0.0)


def test_zero_strength_gives_no_force() -> None:
    f = _cohesion(2, strength=0.0).forces(_pair(2 * RADIUS), np.ones(2, dtype=bool))
    assert f.shape == (2, 3) and np.all(f == 0.0)


def test_inactive_particles_get_no_force_and_exert_none() -> None:
    pos = np.array([[0.0, 0.0, 0.0], [0.011, 0.0, 0.0], [0.0, 0.011, 0.0]])
    active = np.array([True, True, False])
    f = _cohesion(3).forces(pos, active)
    assert np.all(f[2] == 0.0)
    assert f[0, 1] == 0.0  # particle 0 is not pulled toward inactive particle 2 (along +y)
    assert f[0, 0] > 0
    assert np.all(_cohesion(3).forces(pos, np.array([True, False, False])) == 0.0)  # a single active particle


def test_cluster_forces_are_equal_and_opposite_and_attractive() -> None:
    rng = np.random.default_rng(7)
    n = 200
    radii = rng.uniform(0.004, 0.006, n)
    masses = rng.uniform(0.5e-3, 2e-3, n)
    pos = rng.uniform(0.0, 0.06, size=(n, 3))
    active = rng.random(n) < 0.9
    f = Cohesion(C, RANGE, radii, masses).forces(pos, active)
    assert np.any(f != 0.0)
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-12)  # momentum conserved
    # attraction: sum_i f_i . x_i = -sum_pairs |f_ij| d_ij < 0 for central attractive pair forces
    assert float(np.einsum("ij,ij->", f, pos - pos.mean(axis=0))) < 0.0
    assert np.all(f[~active] == 0.0)
    assert np.all(np.isfinite(f))


def test_coincident_particles_do_not_produce_nan() -> None:
    f = _cohesion(2).forces(np.zeros((2, 3)), np.ones(2, dtype=bool))
    assert np.all(np.isfinite(f)) and np.all(f == 0.0)


def test_mixture_fills_like_its_liquid_and_nothing_overlaps() -> None:
    """The solids of a mixture take lattice sites; the liquid keeps its own spacing (a lattice
    spaced for the solids left the soup a sparse layer that no spoon could scoop)."""
    from scipy.spatial import cKDTree

    bowl = make_bowl(load_bowl("white_circular"))
    soup = place_particles(load_food("soup"), bowl, 0.5, np.random.default_rng(0))
    water = place_particles(load_food("water"), bowl, 0.5, np.random.default_rng(0))
    assert soup.count > 0.6 * water.count
    frac = soup.solid.mean()
    assert 0.1 < frac < 0.3  # soup.yaml asks for 0.2
    pairs = cKDTree(soup.positions_m).query_pairs(0.02, output_type="ndarray")
    gap = np.linalg.norm(soup.positions_m[pairs[:, 0]] - soup.positions_m[pairs[:, 1]], axis=1)
    gap -= soup.radii_m[pairs[:, 0]] + soup.radii_m[pairs[:, 1]]
    assert gap.min() > 0.0
