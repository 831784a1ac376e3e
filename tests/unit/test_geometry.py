"""Unit tests for policies.geometry: scooping point search and bowl fullness."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from policies import geometry
from policies.geometry import (
    EmptyMaskError,
    ScoopPoint,
    boundary_distance,
    fill_fraction_from_count,
    fullness,
    local_density,
    scoop_point,
)

BoolImage = npt.NDArray[np.bool_]


def disc(shape: tuple[int, int], centre: tuple[float, float], radius: float) -> BoolImage:
    rows, cols = np.indices(shape)
    return np.asarray((rows - centre[0]) ** 2 + (cols - centre[1]) ** 2 <= radius**2)


def test_disc_point_is_centre_with_full_density() -> None:
    mask = disc((65, 65), (32, 32), 12)
    p = scoop_point(mask, r=7, m=4.0)
    assert math.hypot(p.row - 32, p.col - 32) <= 1.5
    assert not p.margin_relaxed
    assert p.margin_px == 4.0
    assert p.density == 1.0
    assert p.boundary_distance_px >= 12.0
    assert mask[p.row, p.col]


def test_ring_point_on_ring_not_in_hole() -> None:
    shape = (64, 64)
    outer = disc(shape, (32, 32), 20)
    hole = disc(shape, (32, 32), 8)
    ring = outer & ~hole
    p = scoop_point(ring, r=7, m=4.0)
    assert ring[p.row, p.col]
    assert not hole[p.row, p.col]
    assert 8 < math.hypot(p.row - 32, p.col - 32) <= 20
    assert not p.margin_relaxed
    assert p.boundary_distance_px >= 4.0
    assert p.density == 1.0


def test_two_blobs_point_in_bigger_blob() -> None:
    shape = (48, 80)
    big = disc(shape, (24, 56), 10)
    small = disc(shape, (24, 14), 4)
    p = scoop_point(big | small, r=7, m=4.0)
    assert big[p.row, p.col]
    assert not p.margin_relaxed


def test_density_beats_size() -> None:
    # A large sparse (checkerboard) patch and a smaller solid square: density, not area, decides.
    mask = np.zeros((40, 80), dtype=bool)
    rows, cols = np.indices((30, 30))
    mask[5:35, 2:32] = (rows + cols) % 2 == 0
    mask[12:24, 50:62] = True
    p = scoop_point(mask, r=5, m=1.0)
    assert 12 <= p.row < 24 and 50 <= p.col < 62
    assert p.density == 1.0


def test_thin_strip_relaxes_margin() -> None:
    mask = np.zeros((32, 32), dtype=bool)
    mask[10:13, 2:30] = True  # 3 px wide: max boundary distance is 2 px
    p = scoop_point(mask, r=7, m=4.0)
    assert p.margin_relaxed
    assert p.margin_px == pytest.approx(2.0)
    assert p.margin_px < 4.0
    assert mask[p.row, p.col]
    assert p.row == 11
    assert p.boundary_distance_px == pytest.approx(2.0)


def test_margin_is_inclusive() -> None:
    mask = np.zeros((15, 15), dtype=bool)
    mask[4:11, 4:11] = True  # 7 x 7 square: its centre is exactly 4 px from the nearest non-food pixel
    p = scoop_point(mask, r=7, m=4.0)
    assert not p.margin_relaxed
    assert (p.row, p.col) == (7, 7)
    assert p.boundary_distance_px == 4.0


def test_empty_mask_raises() -> None:
    with pytest.raises(EmptyMaskError, match="empty"):
        scoop_point(np.zeros((10, 12), dtype=bool))
    assert issubclass(EmptyMaskError, ValueError)


def test_valid_region_excludes_left_half() -> None:
    shape = (64, 64)
    mask = disc(shape, (32, 28), 20)
    # Unconstrained, the point is the disc centre, in the left half.
    assert scoop_point(mask, r=7, m=4.0).col < 32
    valid = np.zeros(shape, dtype=bool)
    valid[:, 32:] = True
    p = scoop_point(mask, r=7, m=4.0, valid=valid)
    assert p.col >= 32
    assert mask[p.row, p.col]
    assert not p.margin_relaxed
    assert p.boundary_distance_px >= 4.0


def test_valid_region_excluding_all_food_raises() -> None:
    mask = np.zeros((20, 20), dtype=bool)
    mask[2:8, 2:8] = True
    valid = np.zeros((20, 20), dtype=bool)
    valid[10:, 10:] = True
    with pytest.raises(EmptyMaskError, match="valid region excludes every food pixel"):
        scoop_point(mask, valid=valid)


def test_valid_shape_mismatch_raises() -> None:
    with pytest.raises(ValueError, match=r"\(5, 5\)"):
        scoop_point(np.ones((4, 4), dtype=bool), valid=np.ones((5, 5), dtype=bool))


@pytest.mark.parametrize("r", [4, 0, -3, 2.0, True])
def test_bad_r_raises(r: object) -> None:
    with pytest.raises(ValueError, match=r"\br\b"):
        scoop_point(np.ones((9, 9), dtype=bool), r=r)  # type: ignore[arg-type]


@pytest.mark.parametrize("m", [-1.0, float("nan"), float("inf")])
def test_bad_m_raises(m: float) -> None:
    with pytest.raises(ValueError, match=r"\bm\b"):
        scoop_point(np.ones((9, 9), dtype=bool), m=m)


def test_non_2d_mask_raises_naming_shape() -> None:
    with pytest.raises(ValueError, match=r"\(4, 4, 3\)"):
        scoop_point(np.ones((4, 4, 3), dtype=bool))
    with pytest.raises(ValueError, match=r"\(6,\)"):
        scoop_point(np.ones(6, dtype=bool))


def test_non_bool_values_rejected_but_01_ints_accepted() -> None:
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        scoop_point(np.full((3, 3), 0.5))
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        scoop_point(np.full((3, 3), 255, dtype=np.uint8))
    with pytest.raises(ValueError, match="dtype"):
        scoop_point(np.array([["a", "b"], ["c", "d"]]))
    ints = np.zeros((9, 9), dtype=np.uint8)
    ints[2:7, 2:7] = 1
    assert scoop_point(ints, r=3, m=1.0) == scoop_point(ints.astype(bool), r=3, m=1.0)


def test_normalised_xy_consistent_with_row_col() -> None:
    # Non-square image and a single food pixel, so a row/col or H/W swap would show.
    mask = np.zeros((20, 50), dtype=bool)
    mask[3, 41] = True
    p = scoop_point(mask)
    assert (p.row, p.col) == (3, 41)
    assert p.x == pytest.approx(41.5 / 50)
    assert p.y == pytest.approx(3.5 / 20)
    assert p.margin_relaxed and p.margin_px == pytest.approx(1.0)
    assert isinstance(p, ScoopPoint)


def test_symmetric_tie_goes_to_lowest_row_major_index() -> None:
    mask = np.zeros((30, 44), dtype=bool)
    mask[10:19, 5:14] = True  # centre (14, 9)
    mask[10:19, 30:39] = True  # centre (14, 34); mirror image about the centroid
    p = scoop_point(mask, r=3, m=2.0)
    assert (p.row, p.col) == (14, 9)


def test_centroid_tie_break() -> None:
    mask = np.zeros((30, 44), dtype=bool)
    mask[10:19, 5:14] = True
    mask[10:19, 30:39] = True
    mask[14, 42] = True  # pulls the centroid to the right; itself no candidate (d = 1 < m)
    p = scoop_point(mask, r=3, m=2.0)
    assert (p.row, p.col) == (14, 34)


def test_image_border_counts_as_non_food() -> None:
    mask = np.ones((5, 7), dtype=bool)
    d = boundary_distance(mask)
    assert d[0, 0] == 1.0 and d[2, 3] == 3.0
    dens = local_density(mask, 3)
    assert dens[0, 0] == pytest.approx(4 / 9) and dens[2, 3] == 1.0
    p = scoop_point(mask, r=3, m=4.0)
    assert p.margin_relaxed and (p.row, p.col) == (2, 3)


def test_geometry_imports_only_numpy_scipy_and_stdlib() -> None:
    tree = ast.parse(Path(geometry.__file__).read_text())
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module is not None:
            roots.add(node.module.split(".")[0])
    assert roots <= {"__future__", "math", "operator", "dataclasses", "typing", "numpy", "scipy"}, roots


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(
    mask=hnp.arrays(np.bool_, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=12)),
    r=st.sampled_from([1, 3, 5]),
    m=st.floats(min_value=0.0, max_value=4.0),
)
def test_property_point_is_food_and_respects_margin(mask: BoolImage, r: int, m: float) -> None:
    if not mask.any():
        mask = mask.copy()
        mask[mask.shape[0] // 2, mask.shape[1] // 2] = True
    p = scoop_point(mask, r=r, m=m)
    assert mask[p.row, p.col]
    d = boundary_distance(mask)
    assert p.boundary_distance_px == d[p.row, p.col]
    if p.margin_relaxed:
        assert p.margin_px < m
        assert p.boundary_distance_px == pytest.approx(d.max())
    else:
        assert p.margin_px == m
        assert p.boundary_distance_px >= m
        # No other candidate is denser.
        dens = local_density(mask, r)
        assert p.density >= dens[mask & (d >= m)].max() - 1e-9
    assert 0.0 <= p.density <= 1.0
    assert 0.0 < p.x < 1.0 and 0.0 < p.y < 1.0


@pytest.mark.parametrize(
    ("height", "depth", "expected"),
    [(0.0, 0.05, 0.0), (0.025, 0.05, 0.5), (0.05, 0.05, 1.0), (0.08, 0.05, 1.0), (-0.01, 0.05, 0.0)],
)
def test_fullness(height: float, depth: float, expected: float) -> None:
    assert fullness(height, depth) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("height", "depth"),
    [(0.01, 0.0), (0.01, -0.05), (float("nan"), 0.05), (0.01, float("inf")), (float("inf"), 0.05)],
)
def test_fullness_rejects_bad_input(height: float, depth: float) -> None:
    with pytest.raises(ValueError):
        fullness(height, depth)


def test_fill_fraction_from_count() -> None:
    assert fill_fraction_from_count(0, 200) == 0.0
    assert fill_fraction_from_count(50, 200) == pytest.approx(0.25)
    assert fill_fraction_from_count(200, 200) == 1.0
    assert fill_fraction_from_count(250, 200) == 1.0
    with pytest.raises(ValueError, match="n_particles_full"):
        fill_fraction_from_count(10, 0)
    with pytest.raises(ValueError, match="n_particles_full"):
        fill_fraction_from_count(10, -5)
    with pytest.raises(ValueError, match="n_particles_now"):
        fill_fraction_from_count(-1, 100)
    with pytest.raises(ValueError, match="n_particles_now"):
        fill_fraction_from_count(1.5, 100)  # type: ignore[arg-type]
