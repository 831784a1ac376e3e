"""Where a scoop is anchored: the scoop point in metres, from the calibrated RGB-D environment camera.

A policy that outputs absolute joint angles memorises one bowl. The anchored policy
(``bc.model.action: anchored``) outputs the spoon tip's next pose relative to the scoop point
instead, so the same scoop lands on another bowl's food. This module measures that anchor once
per scoop, from the first environment frame, with nothing but the camera:

1. The target-food mask (the policy's segmenter) and the interior-point search on it give the
   scoop pixel, as for the image-space scoop point.
2. The depth image and the calibration back-project every pixel into the robot base frame.
3. The anchor is the median 3-D point of the food pixels within ``ANCHOR_RADIUS_PX`` of the scoop
   pixel: a point on the food surface [m]. Food-coloured pixels more than ``FOOD_MAX_HEIGHT_M``
   above the table (the lowest surface in view) are not food in a bowl: a spoon held above it.
4. The rim: the bowl's top edge is the highest surface within ``RIM_SEARCH_M`` of the food,
   excluding anything more than ``RIM_MAX_ABOVE_M`` above the food (the spoon waiting above the
   bowl). ``rim_gap_m`` is its height above the anchor: how far the spoon must rise to clear it.
   The pixels at the rim's height outline the bowl: half their extent, less a typical wall
   (``WALL_M``), is the bowl's inner radius.
5. Where the segmenter's mask covers less than ``MIN_FOOD_OF_CAVITY`` of the bowl's cavity (what
   the camera sees inside the rim outline, below the rim: a food the bowl's colour, say), the
   cavity is taken as the food: in the depth image, what fills a bowl is its food.
6. The floor lies under the food, unseen: it is estimated as the table (the lowest surface in
   view) plus a typical bowl base (``BASE_M``). Where food lies thick above it (``THICK_FOOD_M``,
   as the expert's search), and where it stands highest (its height averaged over
   ``TOP_WINDOW_PX``, within ``TOP_BAND_M`` of the top), at least ``ROOM_M`` inside the wall (room
   for the drag), only there is searched for the scoop point: a partly emptied bowl is scooped
   where food is left, not in the last scoop's hole nor against its wall. Where that leaves no
   food the rules are dropped in turn: the highest, then the thick, then the room rule.

Pure numpy: the runtime and the training data compute it the same way from the same arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from policies.geometry import SCOOP_POINT_M_PX, SCOOP_POINT_R_PX, EmptyMaskError, scoop_point
from policies.segmentation import Segmenter

ANCHOR_RADIUS_PX = 3  # food pixels this near the scoop pixel give the anchor's 3-D point [px]
RIM_SEARCH_M = 0.12  # the rim is searched this far (horizontally) from the food's centre [m]
RIM_MAX_ABOVE_M = 0.07  # ... and at most this high above the anchor (the spoon above it is not rim) [m]
RIM_PERCENTILE = 98.0  # of the heights there: the rim's top, robust to a stray pixel
TABLE_PERCENTILE = 5.0  # of every pixel's height: the table the bowl stands on (most of the view)
FOOD_MAX_HEIGHT_M = 0.12  # food lies in a bowl: a food-coloured pixel higher above the table is not food [m]
BASE_M = 0.006  # a bowl's floor above the table it stands on (every shipped bowl: 5-7 mm) [m]
WALL_M = 0.006  # a bowl's wall, between its outline at the rim and its inner radius [m]
THICK_FOOD_M = 0.016  # food at least this high over the floor is worth a scoop (the expert's rule) [m]
RIM_BAND_M = 0.004  # pixels within this of the rim's height outline the bowl [m]
MIN_FOOD_OF_CAVITY = 0.3  # a food mask smaller than this part of the bowl's cavity missed the food
CAVITY_WALL_M = 0.01  # the cavity's pixels are this far inside the wall (not the inner wall itself) [m]
CAVITY_BELOW_RIM_M = 0.005  # ... this far below the rim [m]
CAVITY_ABOVE_TABLE_M = 0.001  # ... and above the table (not the table seen through a transparent wall) [m]
TOP_WINDOW_PX = 9  # the food's height is averaged over this window (about the dish's width at 128 px) [px]
TOP_BAND_M = 0.004  # the scoop point lies where that average is within this of its highest [m]
ROOM_M = 0.030  # ... and this far inside the bowl's wall: room for the dish behind and the drag ahead [m]
HEADING_OFFSETS_DEG = (45.0, 25.0, 65.0, 85.0)  # drag headings off the radial line from the base, in tie order [deg]
SWEEP_BEHIND_M, SWEEP_AHEAD_M = 0.020, 0.025  # the dish sweeps this far behind and ahead of the anchor [m]
SWEEP_HALF_WIDTH_M = 0.015  # ... within this of that segment [m]
HEADING_ROOM_BEHIND_M, HEADING_ROOM_AHEAD_M = 0.045, 0.035  # the free chord a heading needs (the expert's) [m]
DISH_HALF_WIDTH_M = 0.0185  # half the dish's width plus 2 mm [m]
HEADING_MARGIN = 0.05  # a heading later in the tie order must sweep this much more food to win


class AnchorError(ValueError):
    """The camera data cannot give an anchor; the message says which input is wrong."""


@dataclass(frozen=True)
class ScoopAnchor:
    """point_m (3,): the scoop point on the food surface, robot base frame [m]; rim_gap_m: the bowl
    rim's height above it [m]; xy: the scoop pixel in normalised image coordinates; floor_z_m: the
    estimated height of the bowl's floor [m]; radius_m: the bowl's estimated inner radius [m]."""

    point_m: NDArray[np.float64]
    rim_gap_m: float
    xy: tuple[float, float]
    floor_z_m: float = 0.0
    radius_m: float = 0.0
    centre_m: NDArray[np.float64] | None = None  # (2,) the bowl's centre, base frame [m]
    heading_rad: float = 0.0  # the drag's direction in the horizontal plane, base frame [rad]


def heading_fits(point_xy: NDArray[np.float64], yaw: float, centre_xy: NDArray[np.float64], radius_m: float) -> bool:
    """Whether the dish's corridor along ``yaw`` from ``point_xy``, ``HEADING_ROOM_BEHIND_M`` behind to
    ``HEADING_ROOM_AHEAD_M`` ahead and ``DISH_HALF_WIDTH_M`` to each side, lies inside a round bowl
    (centre_xy, radius_m): its four corners do."""
    u = np.array([np.cos(yaw), np.sin(yaw)])
    n = np.array([-u[1], u[0]])
    corners = [np.asarray(point_xy) + a * u + b * n for a in (-HEADING_ROOM_BEHIND_M, HEADING_ROOM_AHEAD_M)
               for b in (-DISH_HALF_WIDTH_M, DISH_HALF_WIDTH_M)]
    return bool((np.linalg.norm(np.array(corners) - centre_xy, axis=-1) <= radius_m).all())


def scoop_heading(
    food_xy: NDArray[np.float64],
    food_depth: NDArray[np.float64],
    point_xy: NDArray[np.float64],
    centre_xy: NDArray[np.float64],
    radius_m: float,
) -> float:
    """The heading [rad] of a drag from ``point_xy`` (2,) that sweeps the most food: food_xy (N, 2)
    [m] and food_depth (N,) [m over the floor] are the food's points; centre_xy (2,) and radius_m
    the bowl (radius 0: unknown, no room rule). Rule 7 of the module's docstring."""
    point_xy = np.asarray(point_xy, dtype=np.float64)
    radial = float(np.arctan2(centre_xy[1], centre_xy[0]))
    rel = np.asarray(food_xy, dtype=np.float64) - point_xy
    depth = np.maximum(np.asarray(food_depth, dtype=np.float64), 0.0)
    best_yaw, best_score = radial + np.deg2rad(HEADING_OFFSETS_DEG[0]), -1.0
    for off in HEADING_OFFSETS_DEG:
        yaw = radial + float(np.deg2rad(off))
        u = np.array([np.cos(yaw), np.sin(yaw)])
        s = np.clip(rel @ u, -SWEEP_BEHIND_M, SWEEP_AHEAD_M)
        near = np.linalg.norm(rel - s[:, None] * u, axis=-1) <= SWEEP_HALF_WIDTH_M
        score = float(depth[near].sum())
        if radius_m > 0.0 and not heading_fits(point_xy, yaw, centre_xy, radius_m):
            score *= 0.5
        if score > best_score * (1.0 + HEADING_MARGIN):
            best_yaw, best_score = yaw, score
    return float(np.arctan2(np.sin(best_yaw), np.cos(best_yaw)))


def backproject(
    depth: NDArray[np.float32], K: NDArray[np.float64], T_base_cam: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Every pixel of a depth image (H, W) [m along the optical axis] as a point (H, W, 3) in the
    base frame; K (3, 3) intrinsics, T_base_cam (4, 4) in OpenCV axes; pixel centres at +0.5."""
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise AnchorError(f"a depth image is (H, W), got shape {d.shape}")
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_base_cam, dtype=np.float64)
    if K.shape != (3, 3) or T.shape != (4, 4):
        raise AnchorError(f"the calibration needs K (3, 3) and T_base_cam (4, 4), got {K.shape} and {T.shape}")
    h, w = d.shape
    cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5, indexing="xy")
    x = (cols - K[0, 2]) / K[0, 0] * d
    y = (rows - K[1, 2]) / K[1, 1] * d
    pc = np.stack([x, y, d], axis=-1)
    return pc @ T[:3, :3].T + T[:3, 3]


def scoop_anchor(
    rgb: NDArray[np.uint8],
    depth: NDArray[np.float32] | None,
    K: NDArray[np.float64] | None,
    T_base_cam: NDArray[np.float64] | None,
    segmenter: Segmenter,
) -> ScoopAnchor | None:
    """The anchor of the scoop seen in one environment frame, or None when no food is seen.
    Raises AnchorError when the frame has no depth or no calibration (an RGB-only camera)."""
    if depth is None or K is None or T_base_cam is None:
        raise AnchorError(
            "the anchored policy needs the environment camera's depth image and calibration "
            "(Frames.env_depth, Frames.env_camera): an RGB-D camera; this frame has "
            f"{'no depth' if depth is None else 'no calibration'}"
        )
    if depth.shape != rgb.shape[:2]:
        raise AnchorError(f"the depth image is {depth.shape}, the colour image {rgb.shape[:2]}: they must match")
    pts = backproject(depth, K, T_base_cam)
    valid = np.isfinite(pts).all(-1) & (np.asarray(depth) > 0.0)
    table_z = float(np.percentile(pts[valid][:, 2], TABLE_PERCENTILE)) if valid.any() else 0.0
    # not food-coloured things held above the bowl (before the search: the point must be on food)
    food = segmenter.segment(rgb) & valid & (pts[..., 2] <= table_z + FOOD_MAX_HEIGHT_M)
    if not food.any():
        return None
    z = pts[..., 2]
    # the rim, and the bowl it outlines
    food_centre = np.median(pts[food][:, :2], axis=0)
    horiz = np.linalg.norm(pts[..., :2] - food_centre, axis=-1)
    band = valid & (horiz <= RIM_SEARCH_M) & (z <= float(np.median(z[food])) + RIM_MAX_ABOVE_M)
    rim_z = float(np.percentile(z[band], RIM_PERCENTILE)) if band.any() else float(np.max(z[food]))
    rim = band & (np.abs(z - rim_z) <= RIM_BAND_M)
    centre, radius = food_centre, 0.0
    if rim.any():
        lo, hi = np.percentile(pts[rim][:, :2], [1.0, 99.0], axis=0)
        centre, radius = 0.5 * (lo + hi), max(float(np.mean(hi - lo)) / 2.0 - WALL_M, 0.0)
    # what fills the bowl's cavity (inside the rim, clear of the wall, below the rim): where the
    # segmenter sees little of it (a food the colour of the bowl, say), the cavity is the food
    if radius > 0.0:
        cavity = valid & (np.linalg.norm(pts[..., :2] - centre, axis=-1) <= radius - CAVITY_WALL_M)
        cavity &= (z <= rim_z - CAVITY_BELOW_RIM_M) & (z > table_z + CAVITY_ABOVE_TABLE_M)
        if food.sum() < MIN_FOOD_OF_CAVITY * cavity.sum():
            food = cavity
    # where to search: thick food, where it stands highest, with room for the scoop inside the wall
    floor_z = table_z + BASE_M
    thick = food & (z >= floor_z + THICK_FOOD_M)
    n = ndimage.uniform_filter(food.astype(np.float64), size=TOP_WINDOW_PX)
    mean_z = ndimage.uniform_filter(np.where(food, z, 0.0), size=TOP_WINDOW_PX) / np.maximum(n, 1e-9)
    room = np.linalg.norm(pts[..., :2] - centre, axis=-1) <= radius - ROOM_M if radius > 0.0 else food
    fits = thick & room if (thick & room).any() else thick
    top = fits & (mean_z >= float(mean_z[fits].max()) - TOP_BAND_M) if fits.any() else fits
    for region in (top, thick & room, food & room, thick, food):
        if region.any():
            break
    try:
        sp = scoop_point(food, r=SCOOP_POINT_R_PX, m=SCOOP_POINT_M_PX, valid=region)
    except EmptyMaskError:
        return None
    rr, cc = np.ogrid[: food.shape[0], : food.shape[1]]
    near = food & ((rr - sp.row) ** 2 + (cc - sp.col) ** 2 <= ANCHOR_RADIUS_PX**2)
    point = np.median(pts[near if near.any() else food], axis=0)
    centre = np.asarray(centre, dtype=np.float64)
    yaw = scoop_heading(pts[food][:, :2], z[food] - floor_z, point[:2], centre, radius)
    return ScoopAnchor(point_m=point, rim_gap_m=max(rim_z - float(point[2]), 0.0), xy=(sp.x, sp.y),
                       floor_z_m=floor_z, radius_m=radius, centre_m=centre, heading_rad=yaw)
