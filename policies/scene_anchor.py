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

Pure numpy: the runtime and the training data compute it the same way from the same arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from policies.geometry import SCOOP_POINT_M_PX, SCOOP_POINT_R_PX, EmptyMaskError, scoop_point
from policies.segmentation import Segmenter

ANCHOR_RADIUS_PX = 3  # food pixels this near the scoop pixel give the anchor's 3-D point [px]
RIM_SEARCH_M = 0.12  # the rim is searched this far (horizontally) from the food's centre [m]
RIM_MAX_ABOVE_M = 0.07  # ... and at most this high above the anchor (the spoon above it is not rim) [m]
RIM_PERCENTILE = 98.0  # of the heights there: the rim's top, robust to a stray pixel
TABLE_PERCENTILE = 5.0  # of every pixel's height: the table the bowl stands on (most of the view)
FOOD_MAX_HEIGHT_M = 0.12  # food lies in a bowl: a food-coloured pixel higher above the table is not food [m]


class AnchorError(ValueError):
    """The camera data cannot give an anchor; the message says which input is wrong."""


@dataclass(frozen=True)
class ScoopAnchor:
    """point_m (3,): the scoop point on the food surface, robot base frame [m]; rim_gap_m: the bowl
    rim's height above it [m]; xy: the scoop pixel in normalised image coordinates."""

    point_m: NDArray[np.float64]
    rim_gap_m: float
    xy: tuple[float, float]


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
    try:
        sp = scoop_point(food, r=SCOOP_POINT_R_PX, m=SCOOP_POINT_M_PX)
    except EmptyMaskError:
        return None
    rr, cc = np.ogrid[: food.shape[0], : food.shape[1]]
    near = food & ((rr - sp.row) ** 2 + (cc - sp.col) ** 2 <= ANCHOR_RADIUS_PX**2)
    point = np.median(pts[near if near.any() else food], axis=0)
    centre = np.median(pts[food][:, :2], axis=0)
    horiz = np.linalg.norm(pts[..., :2] - centre, axis=-1)
    band = valid & (horiz <= RIM_SEARCH_M) & (pts[..., 2] <= point[2] + RIM_MAX_ABOVE_M)
    rim_z = float(np.percentile(pts[band][:, 2], RIM_PERCENTILE)) if band.any() else float(point[2])
    return ScoopAnchor(point_m=point, rim_gap_m=max(rim_z - float(point[2]), 0.0), xy=(sp.x, sp.y))
