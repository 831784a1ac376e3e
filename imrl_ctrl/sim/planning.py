"""Geometry for planning a scoop: spoon-tip poses, the spoon's clearance to the bowl, the bowl's
chords, and the food seen from above (the ground-truth food mask and surface height).

Pure numpy on a BowlGeometry; used by the scripted demonstrator and by recorders.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.sim.bowls import BowlGeometry
from imrl_ctrl.sim.privileged import SimPrivileged
from imrl_ctrl.sim.robot import (
    DISH_TIP_FROM_BACK_M,
    SPOON_DISH_HALF_WIDTH_M,
    SPOON_DISH_MAX_M,
    T_TOOL0_DISH,
    T_TOOL0_TIP,
    IKError,
    fk_tool0,
    ik_closest,
)

GRID_M = 0.002  # food mask cell size [m]


def _spoon_points() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points on the spoon and wrist in the tool0 frame (n, 3) [m] and their radii (n,) [m]."""
    pts, rad = [], []
    for z in np.linspace(0.016, 0.126, 8):  # handle
        pts.append([0.0, 0.0, z])
        rad.append(0.004)  # the handle is 5 mm thick in the plane the spoon tilts in
    R, t = T_TOOL0_DISH[:3, :3], T_TOOL0_DISH[:3, 3]
    for x in (0.0, float(SPOON_DISH_MAX_M[0])):  # dish: floor and wall tops, corners and mid-points
        for y in (-SPOON_DISH_HALF_WIDTH_M, 0.0, SPOON_DISH_HALF_WIDTH_M):
            for z in (0.0, 0.5 * DISH_TIP_FROM_BACK_M, DISH_TIP_FROM_BACK_M):
                pts.append((t + R @ np.array([x, y, z])).tolist())
                rad.append(0.001)
    for z in (-0.005, -0.03):  # wrist 3 housing behind the flange
        pts.append([0.0, 0.0, z])
        rad.append(0.035)
    return np.array(pts), np.array(rad)


_SPOON_PTS, _SPOON_RAD = _spoon_points()
_T_TIP_TOOL0 = np.linalg.inv(T_TOOL0_TIP)


_N_HANDLE = 8  # the first points are the handle; then the dish; the wrist last
_N = len(_SPOON_PTS)
#: which points each ``part`` checks (built once: ``spoon_points`` runs on every policy step)
_PART_POINTS = {"all": np.arange(_N), "handle": np.r_[0:_N_HANDLE, _N - 2 : _N], "dish": np.arange(_N_HANDLE, _N - 2)}


def spoon_points(T_base_tip: NDArray[np.float64], part: str = "all") -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The points ``spoon_clearance`` checks, for the tip at pose T_base_tip (4, 4): their positions
    in the base frame (n, 3) [m] and radii (n,) [m]; ``part`` as there."""
    T = T_base_tip @ _T_TIP_TOOL0
    sel = _PART_POINTS[part]
    return _SPOON_PTS[sel] @ T[:3, :3].T + T[:3, 3], _SPOON_RAD[sel]


def spoon_clearance(
    T_base_tip: NDArray[np.float64], bowl: BowlGeometry, origin: NDArray[np.float64], part: str = "all"
) -> float:
    """Smallest distance [m] between the spoon (and wrist) and the bowl solid or the table, for
    the tip at pose T_base_tip (4, 4); negative when they overlap. ``part``: 'all', 'dish', or
    'handle' (the handle and the wrist behind it)."""
    pts, radii = spoon_points(T_base_tip, part)
    p = pts - origin
    d = bowl.inner_boundary_distance(p[:, :2])
    z, rim, floor, wall = p[:, 2], bowl.rim_height_m, bowl.inner_bottom_z_m, bowl.config.wall_thickness_m
    above = np.maximum(z - rim, 0.0)
    over_cavity = np.where(z <= rim, np.minimum(d, z - floor), np.minimum(np.hypot(d, above), z - floor))
    over_wall = z - rim
    h = -d - wall
    outside = np.where(z <= rim, h, np.hypot(h, above))
    dist = np.where(d >= 0.0, over_cavity, np.where(d >= -wall, over_wall, outside))
    dist = np.minimum(dist, z + origin[2])  # the table top is the bowl's base plane
    return float(np.min(dist - radii))


def room_along(
    bowl: BowlGeometry, xy: NDArray[np.float64], u_xy: NDArray[np.float64], length_m: float, half_width_m: float
) -> NDArray[np.bool_]:
    """For points xy (..., 2) in the bowl frame [m]: does a strip of half width half_width_m [m],
    from each point along the unit direction u_xy for length_m [m], lie inside the inner wall?"""
    side = np.array([-u_xy[1], u_xy[0]])
    offsets = np.array(
        [s * u_xy + w * side for w in (-half_width_m, 0.0, half_width_m) for s in np.linspace(0.0, length_m, 12)]
    )
    pts = xy.reshape(1, -1, 2) + offsets[:, None, :]  # (36, P, 2): one vectorised distance query
    inside = bowl.inside_inner_xy(pts.reshape(-1, 2)).reshape(pts.shape[:2])
    return np.asarray(inside.all(axis=0).reshape(xy.shape[:-1]))


def chord(bowl: BowlGeometry, p_xy: NDArray[np.float64], u_xy: NDArray[np.float64]) -> tuple[float, float]:
    """Where the line p + s u (bowl frame, [m]) crosses the inner wall: (s_near < 0 < s_far) [m]."""
    s = np.arange(-0.3, 0.3, 0.0005)
    inside = bowl.inside_inner_xy(p_xy[None, :] + s[:, None] * u_xy[None, :])
    zero = int(np.argmin(np.abs(s)))
    if not inside[zero]:
        raise ValueError("the scoop point lies outside the bowl")
    lo = zero
    while lo > 0 and inside[lo - 1]:
        lo -= 1
    hi = zero
    while hi < s.size - 1 and inside[hi + 1]:
        hi += 1
    return float(s[lo]), float(s[hi])


def heading(yaw_rad: float) -> NDArray[np.float64]:
    """Horizontal unit vector (3,) at angle yaw_rad from the base x axis."""
    return np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])


def tip_pose(p: NDArray[np.float64], u: NDArray[np.float64], pitch_rad: float) -> NDArray[np.float64]:
    """T_base_tip (4, 4): tip at p, dish pointing along horizontal unit u (3,), tipped down by pitch."""
    c, s = np.cos(pitch_rad), np.sin(pitch_rad)
    z_ax = c * u + np.array([0.0, 0.0, -s])  # dish forward
    x_ax = s * u + np.array([0.0, 0.0, c])  # dish normal ("spoon up")
    y_ax = np.cross(z_ax, x_ax)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x_ax, y_ax, z_ax, p
    return T


def tip_params(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The spoon tip's pose at joint positions q (6,) [rad] as (x, y, z [m], pitch, yaw [rad]): the
    tip's position in the base frame, the dish's pitch (tip down > 0) and heading; ``tip_pose``'s
    inverse (a dish kept without roll, as every plan here keeps it)."""
    T = fk_tool0(np.asarray(q, dtype=np.float64)) @ T_TOOL0_TIP
    fwd = T[:3, 2]
    return np.array([*T[:3, 3], np.arcsin(np.clip(-fwd[2], -1.0, 1.0)), np.arctan2(fwd[1], fwd[0])])


def joints_for_tip(
    params: NDArray[np.float64], q_near: NDArray[np.float64], max_step_rad: float
) -> NDArray[np.float64]:
    """Joint positions (6,) [rad] that put the tip at ``params`` (x, y, z, pitch, yaw), on the arm
    branch of ``q_near``; raises IKError when out of reach or only on another branch."""
    p = np.asarray(params, dtype=np.float64)
    if p.shape != (5,) or not np.isfinite(p).all():
        raise IKError(f"a tip pose is 5 finite numbers (x, y, z, pitch, yaw), got {p!r}")
    return ik_closest(tip_pose(p[:3], heading(float(p[4])), float(p[3])), T_TOOL0_TIP, q_near, max_step_rad)


def food_grid(
    priv: SimPrivileged,
) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Top-down ground-truth food mask over the bowl.

    Returns mask (H, W) bool, surface height (H, W) [m] (world z of the top of the food, NaN where
    none), cell centres (H, W, 2) world xy [m], and the cells where the spoon fits (H, W) bool.
    """
    bowl = priv.bowl
    half = bowl.config.inner_radius_m
    n = int(np.ceil(2 * half / GRID_M))
    axis = -half + (np.arange(n) + 0.5) * GRID_M
    gx, gy = np.meshgrid(axis, axis, indexing="xy")
    centres = np.stack([gx, gy], axis=-1) + priv.bowl_origin_m[:2]
    mask = np.zeros((n, n), dtype=bool)
    height = np.full((n, n), np.nan)
    pos = priv.particles_m - priv.bowl_origin_m
    inside = bowl.inner_boundary_distance(pos[:, :2]) > -priv.radii_m
    for (x, y, z), r in zip(pos[inside], priv.radii_m[inside], strict=True):
        c0, c1 = int((x - r + half) / GRID_M), int(np.ceil((x + r + half) / GRID_M))
        r0, r1 = int((y - r + half) / GRID_M), int(np.ceil((y + r + half) / GRID_M))
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, n), min(r1, n)
        if c0 >= c1 or r0 >= r1:
            continue
        sub = (gx[r0:r1, c0:c1] - x) ** 2 + (gy[r0:r1, c0:c1] - y) ** 2 <= r * r
        mask[r0:r1, c0:c1] |= sub
        top = z + r + priv.bowl_origin_m[2]
        h = height[r0:r1, c0:c1]
        h[sub] = np.fmax(h[sub], top)
    local = np.stack([gx, gy], axis=-1).reshape(-1, 2)
    fits = (bowl.inner_boundary_distance(local) >= 0.028).reshape(n, n)
    return mask, height, centres, fits
