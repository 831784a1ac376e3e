"""The scoop anchor from an RGB-D frame: back-projection, the anchor on the food, the rim above it."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from policies.scene_anchor import (
    HEADING_OFFSETS_DEG,
    AnchorError,
    backproject,
    heading_fits,
    scoop_anchor,
    scoop_heading,
)

SIZE = 64
F_PX = 60.0


def _camera(height_m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A camera ``height_m`` above the origin looking straight down (OpenCV axes: z down the table)."""
    K = np.array([[F_PX, 0.0, SIZE / 2], [0.0, F_PX, SIZE / 2], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # x right, y down in the image = -y in the world, z down
    T[:3, 3] = [0.0, 0.0, height_m]
    return K, T


class _MaskSegmenter:
    """A segmenter that returns a fixed mask (the anchor's logic, not segmentation, is under test)."""

    def __init__(self, mask: NDArray[np.bool_]) -> None:
        self.mask = mask

    def segment(self, rgb: NDArray[np.uint8]) -> NDArray[np.bool_]:
        return self.mask


def _scene(food_z: float, rim_z: float, cam_z: float = 0.5) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Depth of a table at z 0 with a ring (the rim) at rim_z around a food disc at food_z."""
    rr, cc = np.mgrid[:SIZE, :SIZE]
    r = np.hypot(rr + 0.5 - SIZE / 2, cc + 0.5 - SIZE / 2)
    z = np.zeros((SIZE, SIZE))
    food = r < 10
    z[food] = food_z
    z[(r >= 10) & (r < 12)] = rim_z
    return (cam_z - z).astype(np.float32), food


def test_backprojection_puts_each_pixel_back_where_it_was_seen() -> None:
    K, T = _camera(0.5)
    depth = np.full((SIZE, SIZE), 0.5, dtype=np.float32)
    pts = backproject(depth, K, T)
    assert np.allclose(pts[..., 2], 0.0, atol=1e-9)
    # the image centre is under the camera; a pixel 30 columns right is 30/60 * 0.5 m to the +x side
    assert np.allclose(pts[SIZE // 2, SIZE // 2, :2], [0.5 / F_PX * 0.5, -0.5 / F_PX * 0.5], atol=1e-9)
    assert pts[32, 62, 0] == pytest.approx((62.5 - 32) / F_PX * 0.5)
    assert pts[2, 32, 1] > 0.0  # the image's top is the world's +y here


def test_the_anchor_is_on_the_food_and_the_rim_gap_is_its_height_below_the_rim() -> None:
    K, T = _camera(0.5)
    depth, food = _scene(food_z=0.03, rim_z=0.07)
    a = scoop_anchor(np.zeros((SIZE, SIZE, 3), np.uint8), depth, K, T, _MaskSegmenter(food))
    assert a is not None
    assert a.point_m[2] == pytest.approx(0.03, abs=1e-6)
    assert np.hypot(*a.point_m[:2]) < 0.01  # the interior point of a disc is near its centre
    assert a.rim_gap_m == pytest.approx(0.04, abs=1e-6)
    deeper, food2 = _scene(food_z=0.01, rim_z=0.07)
    b = scoop_anchor(np.zeros((SIZE, SIZE, 3), np.uint8), deeper, K, T, _MaskSegmenter(food2))
    assert b is not None and b.rim_gap_m == pytest.approx(0.06, abs=1e-6)


def test_no_food_no_anchor_and_no_depth_is_a_clear_error() -> None:
    K, T = _camera(0.5)
    depth, food = _scene(0.03, 0.07)
    rgb = np.zeros((SIZE, SIZE, 3), np.uint8)
    assert scoop_anchor(rgb, depth, K, T, _MaskSegmenter(np.zeros_like(food))) is None
    with pytest.raises(AnchorError, match="depth"):
        scoop_anchor(rgb, None, K, T, _MaskSegmenter(food))
    with pytest.raises(AnchorError, match="calibration"):
        scoop_anchor(rgb, depth, None, None, _MaskSegmenter(food))
    with pytest.raises(AnchorError, match="must match"):
        scoop_anchor(rgb, depth[:10], K, T, _MaskSegmenter(food))


def test_food_coloured_pixels_held_high_above_the_table_are_not_the_food() -> None:
    K, T = _camera(0.5)
    depth, food = _scene(food_z=0.03, rim_z=0.07)
    mask = food.copy()
    mask[:19, :] = True  # a food-coloured band as wide as the food (a spoon held above, say) ...
    depth[:19, :] = 0.5 - 0.30  # ... 0.3 m above the table
    a = scoop_anchor(np.zeros((SIZE, SIZE, 3), np.uint8), depth, K, T, _MaskSegmenter(mask))
    assert a is not None and a.point_m[2] == pytest.approx(0.03, abs=1e-6), "the anchor stays on the food"
    assert np.hypot(*a.point_m[:2]) < 0.01, "and the scoop point is searched on the food alone"


def test_the_bowl_is_outlined_at_the_rim_and_the_floor_is_the_table_plus_a_base() -> None:
    from policies.scene_anchor import BASE_M, WALL_M

    K, T = _camera(0.5)
    depth, food = _scene(food_z=0.03, rim_z=0.07)
    a = scoop_anchor(np.zeros((SIZE, SIZE, 3), np.uint8), depth, K, T, _MaskSegmenter(food))
    assert a is not None and a.centre_m is not None
    px_m = (0.5 - 0.07) / F_PX  # one pixel at the rim's height
    assert a.radius_m == pytest.approx(12 * px_m - WALL_M, abs=1.5 * px_m)  # the ring's outer edge, less a wall
    assert np.hypot(*a.centre_m) < px_m
    assert a.floor_z_m == pytest.approx(0.0 + BASE_M)


def test_where_the_segmenter_misses_the_food_what_fills_the_bowl_is_the_food() -> None:
    K, T = _camera(0.5)
    depth, food = _scene(food_z=0.03, rim_z=0.07)
    mask = np.zeros_like(food)
    mask[27:29, 27:29] = True  # four food pixels near the disc's edge: a food the colour of the bowl
    a = scoop_anchor(np.zeros((SIZE, SIZE, 3), np.uint8), depth, K, T, _MaskSegmenter(mask))
    assert a is not None and a.point_m[2] == pytest.approx(0.03, abs=1e-6)
    assert np.hypot(*a.point_m[:2]) < 0.01, "the interior point of the bowl's cavity, not of the four pixels"


def _grid(centre: tuple[float, float], radius: float) -> NDArray[np.float64]:
    """Food points on a 2 mm grid over a disc of ``radius`` around ``centre`` (base frame) [m]."""
    a = np.arange(-radius, radius + 1e-9, 0.002)
    xy = np.stack(np.meshgrid(a, a), -1).reshape(-1, 2)
    return xy[np.linalg.norm(xy, axis=-1) <= radius] + np.asarray(centre)


def test_the_heading_drags_through_the_food_not_across_the_last_scoops_hole() -> None:
    centre = np.array([0.15, -0.29])
    radial = np.arctan2(centre[1], centre[0])
    xy = _grid(tuple(centre), 0.055)
    yaws = radial + np.deg2rad(np.array(HEADING_OFFSETS_DEG))
    # a uniform bowl: the headings sweep about the same food, so the tie goes to 45 deg off radial
    assert scoop_heading(xy, np.full(len(xy), 0.02), centre, centre, 0.058) == pytest.approx(yaws[0])
    # the last scoop's hole ahead of the anchor along 45 deg: the drag goes another way
    u45 = np.array([np.cos(yaws[0]), np.sin(yaws[0])])
    hole = np.where(np.linalg.norm(xy - (centre + 0.02 * u45), axis=-1) < 0.015, 0.0, 0.02)
    assert abs(scoop_heading(xy, hole, centre, centre, 0.058) - yaws[0]) > np.deg2rad(15.0)
    # thin food everywhere and a heap 24 mm ahead along 85 deg: a drag near it (65 or 85 deg)
    u85 = np.array([np.cos(yaws[3]), np.sin(yaws[3])])
    heap = np.where(np.linalg.norm(xy - (centre + 0.024 * u85), axis=-1) < 0.005, 0.03, 0.002)
    got = scoop_heading(xy, heap, centre, centre, 0.058)
    assert got == pytest.approx(yaws[2]) or got == pytest.approx(yaws[3])


def test_a_heading_whose_drag_would_leave_the_bowl_loses_to_one_that_fits() -> None:
    centre = np.array([0.15, -0.29])
    radial = np.arctan2(centre[1], centre[0])
    xy = _grid(tuple(centre), 0.055)
    depth = np.full(len(xy), 0.02)
    point = centre + np.array([0.0, 0.016])  # here only the drag 85 deg off radial fits inside the wall
    assert not heading_fits(point, radial + np.deg2rad(45.0), centre, 0.058)
    assert heading_fits(point, radial + np.deg2rad(85.0), centre, 0.058)
    assert scoop_heading(xy, depth, point, centre, 0.058) == pytest.approx(radial + np.deg2rad(85.0))
    # with no bowl outline (radius 0) there is no room rule, and the tie goes to 45 deg again
    assert scoop_heading(xy, depth, point, centre, 0.0) == pytest.approx(radial + np.deg2rad(45.0))
