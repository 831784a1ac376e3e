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
7. The heading: the scoop drags the dish away from the robot base, ``HEADING_OFFSETS_DEG`` off
   the radial line through the bowl's centre (the expert's rule), and the point and the heading
   are chosen together, as the expert chooses them: for each heading, the interior point of the
   search region (rule 6) among the pixels from which the dish's corridor along it (the expert's
   ``HEADING_ROOM_BEHIND_M`` behind, ``HEADING_ROOM_AHEAD_M`` ahead) lies inside the bowl; of
   those, the heading whose drag sweeps the most food (the food's height over the floor, summed
   over the dish's corridor) wins. One within ``HEADING_MARGIN`` of another ties, and ties go to
   the offset nearest 45 deg. A partly emptied bowl is scooped through food, not across the hole
   the last scoop left. Where no heading fits anywhere (a small bowl), the point comes first and
   the heading that sweeps the most from it follows, halved where its drag would leave the bowl.

Pure numpy: the runtime and the training data compute it the same way from the same arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from policies.geometry import SCOOP_POINT_M_PX, SCOOP_POINT_R_PX, EmptyMaskError, ScoopPoint, scoop_point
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
DISH_HALF_WIDTH_M = 0.0225  # half the dish's width plus 2 mm [m]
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

    @property
    def rim_z_m(self) -> float:
        """The rim's height in the base frame [m] (the anchor's height plus ``rim_gap_m``)."""
        return float(self.point_m[2]) + self.rim_gap_m

    def room_ahead_m(self, clearance_m: float) -> float | None:
        """How far the tip can go from the point along the heading before it comes within
        ``clearance_m`` of the estimated wall (a circle of the estimated radius; a square bowl's is
        its inscribed one) [m]; None without a bowl estimate or where the point is already that near."""
        if self.centre_m is None or self.radius_m <= clearance_m:
            return None
        p = np.asarray(self.point_m[:2], dtype=np.float64) - self.centre_m
        u = np.array([np.cos(self.heading_rad), np.sin(self.heading_rad)])
        r = self.radius_m - clearance_m
        pu, pp = float(p @ u), float(p @ p)
        if pp >= r * r:
            return None
        return -pu + float(np.sqrt(pu * pu - pp + r * r))

    def reference(self, z: str = "surface") -> tuple[NDArray[np.float64], float]:
        """What an anchored policy's tip poses are relative to, and its level input, for
        ``bc.model.anchor_z`` = z: surface: the scoop point and the rim's height over it; floor: the
        scoop point lowered to the estimated floor and the food's height over the floor [m]."""
        point = np.asarray(self.point_m, dtype=np.float64)
        if z == "floor":
            return np.array([point[0], point[1], self.floor_z_m]), float(point[2] - self.floor_z_m)
        if z != "surface":
            raise ValueError(f"anchor_z must be 'surface' or 'floor', got {z!r}")
        return point.copy(), float(self.rim_gap_m)


def food_depth_m(anchor: ScoopAnchor) -> float:
    """How full the bowl is where it is scooped: the food's height over the estimated floor at the
    scoop point [m] (``bc.model.reference_bins``)."""
    return float(anchor.point_m[2] - anchor.floor_z_m)


def level_input(anchor: ScoopAnchor, anchor_z: str, rim_over_floor_m: float | None = None,
                found: bool | None = True) -> tuple[NDArray[np.float64], float]:
    """``anchor.reference(anchor_z)``, its level replaced, with ``rim_over_floor_m`` (surface heights
    only; ``bc.model.level_rim_over_floor_m``), by the rim gap a bowl whose rim stands that high over
    its floor would show at the food depth measured here: ``rim_over_floor_m - food_depth_m``, at
    least 0. Where food was not ``found`` the anchor is a default one and keeps its stored level."""
    point, level = anchor.reference(anchor_z)
    if rim_over_floor_m is not None and anchor_z == "surface" and found:
        level = max(float(rim_over_floor_m) - food_depth_m(anchor), 0.0)
    return point, level


def measured_food_depth_m(anchor: ScoopAnchor, found: bool | None) -> float:
    """``food_depth_m`` where the segmenter found the food (``found``: the anchor's point is on it),
    NaN where it did not: the anchor is then the default one, and its depth is not a measurement."""
    return food_depth_m(anchor) if found else float("nan")


def depth_group(depth_m: float, edges_m: list[float]) -> int:
    """Which of the ``len(edges_m) + 1`` food-depth groups (ascending edges [m]) ``depth_m`` falls
    in; a depth not measured (NaN: no food found) goes to the middle group (of an even count, the
    deeper of the two)."""
    if not np.isfinite(depth_m):
        return (len(edges_m) + 1) // 2
    return int(np.searchsorted(np.asarray(edges_m, dtype=np.float64), depth_m, side="right"))


def _corners_inside(
    xy: NDArray[np.float64], yaw: float, centre_xy: NDArray[np.float64], radius_m: float
) -> NDArray[np.bool_]:
    """For points xy (..., 2): whether the dish's corridor along ``yaw`` from each,
    ``HEADING_ROOM_BEHIND_M`` behind to ``HEADING_ROOM_AHEAD_M`` ahead and ``DISH_HALF_WIDTH_M`` to
    each side, lies inside a round bowl (centre_xy, radius_m): its four corners do."""
    u = np.array([np.cos(yaw), np.sin(yaw)])
    n = np.array([-u[1], u[0]])
    ok = np.ones(np.shape(xy)[:-1], dtype=bool)
    for a in (-HEADING_ROOM_BEHIND_M, HEADING_ROOM_AHEAD_M):
        for b in (-DISH_HALF_WIDTH_M, DISH_HALF_WIDTH_M):
            ok &= np.linalg.norm(np.asarray(xy) + a * u + b * n - centre_xy, axis=-1) <= radius_m
    return ok


def heading_fits(point_xy: NDArray[np.float64], yaw: float, centre_xy: NDArray[np.float64], radius_m: float) -> bool:
    """Whether the dish's corridor along ``yaw`` from ``point_xy`` (2,) lies inside a round bowl."""
    return bool(_corners_inside(np.asarray(point_xy, dtype=np.float64), yaw, centre_xy, radius_m))


def _swept(rel: NDArray[np.float64], depth: NDArray[np.float64], yaw: float) -> float:
    """The food a drag along ``yaw`` sweeps: the depth (N,) of the food points at rel (N, 2) from the
    anchor within ``SWEEP_HALF_WIDTH_M`` of the segment from ``SWEEP_BEHIND_M`` behind it to
    ``SWEEP_AHEAD_M`` ahead, summed."""
    u = np.array([np.cos(yaw), np.sin(yaw)])
    s = np.clip(rel @ u, -SWEEP_BEHIND_M, SWEEP_AHEAD_M)
    return float(depth[np.linalg.norm(rel - s[:, None] * u, axis=-1) <= SWEEP_HALF_WIDTH_M].sum())


def _headings(centre_xy: NDArray[np.float64]) -> list[float]:
    """The candidate headings [rad], in tie order."""
    radial = float(np.arctan2(centre_xy[1], centre_xy[0]))
    return [radial + float(np.deg2rad(off)) for off in HEADING_OFFSETS_DEG]


def _wrap_yaw(yaw: float) -> float:
    return float(np.arctan2(np.sin(yaw), np.cos(yaw)))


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
    rel = np.asarray(food_xy, dtype=np.float64) - np.asarray(point_xy, dtype=np.float64)
    depth = np.maximum(np.asarray(food_depth, dtype=np.float64), 0.0)
    yaws = _headings(centre_xy)
    best_yaw, best_score = yaws[0], -1.0
    for yaw in yaws:
        score = _swept(rel, depth, yaw)
        if radius_m > 0.0 and not heading_fits(point_xy, yaw, centre_xy, radius_m):
            score *= 0.5
        if score > best_score * (1.0 + HEADING_MARGIN):
            best_yaw, best_score = yaw, score
    return _wrap_yaw(best_yaw)


def _surface_point(food: NDArray[np.bool_], pts: NDArray[np.float64], sp: ScoopPoint) -> NDArray[np.float64]:
    """The 3-D point on the food at the scoop pixel: the median of the food pixels within
    ``ANCHOR_RADIUS_PX`` of it."""
    rr, cc = np.ogrid[: food.shape[0], : food.shape[1]]
    near = food & ((rr - sp.row) ** 2 + (cc - sp.col) ** 2 <= ANCHOR_RADIUS_PX**2)
    return np.asarray(np.median(pts[near if near.any() else food], axis=0), dtype=np.float64)


def _point_and_heading(
    food: NDArray[np.bool_],
    pts: NDArray[np.float64],
    food_xy: NDArray[np.float64],
    food_depth: NDArray[np.float64],
    centre: NDArray[np.float64],
    radius: float,
    regions: tuple[NDArray[np.bool_], ...],
) -> tuple[ScoopPoint, NDArray[np.float64], float] | None:
    """The expert's search on the camera's data: for each heading, the interior point of the first
    region whose pixels leave the dish's corridor along it inside the bowl; of those, the heading
    whose drag sweeps the most food (``HEADING_MARGIN`` ties, in tie order). The next region only
    where no heading fits in this one; None where none fits anywhere."""
    fits = [(yaw, _corners_inside(pts[..., :2], yaw, centre, radius)) for yaw in _headings(centre)]  # once
    for region in regions:
        best: tuple[float, ScoopPoint, NDArray[np.float64], float] | None = None
        for yaw, inside in fits:
            cand = region & inside
            if not cand.any():
                continue
            sp = scoop_point(food, r=SCOOP_POINT_R_PX, m=SCOOP_POINT_M_PX, valid=cand)
            point = _surface_point(food, pts, sp)
            score = _swept(food_xy - point[:2], food_depth, yaw)
            if best is None or score > best[0] * (1.0 + HEADING_MARGIN):
                best = (score, sp, point, _wrap_yaw(yaw))
        if best is not None:
            return best[1], best[2], best[3]
    return None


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
    centre = np.asarray(centre, dtype=np.float64)
    food_xy, food_depth = pts[food][:, :2], np.maximum(z[food] - floor_z, 0.0)
    found = None
    if radius > 0.0:  # the point and the heading together: a drag through food that fits the bowl
        found = _point_and_heading(food, pts, food_xy, food_depth, centre, radius, (top, thick & room, food & room))
    if found is None:  # no heading fits anywhere the rules allow: the point first, then its heading
        for region in (top, thick & room, food & room, thick, food):
            if region.any():
                break
        try:
            sp = scoop_point(food, r=SCOOP_POINT_R_PX, m=SCOOP_POINT_M_PX, valid=region)
        except EmptyMaskError:
            return None
        point = _surface_point(food, pts, sp)
        yaw = scoop_heading(food_xy, food_depth, point[:2], centre, radius)
    else:
        sp, point, yaw = found
    return ScoopAnchor(point_m=point, rim_gap_m=max(rim_z - float(point[2]), 0.0), xy=(sp.x, sp.y),
                       floor_z_m=floor_z, radius_m=radius, centre_m=centre, heading_rad=yaw)
