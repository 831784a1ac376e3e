"""Scripted demonstrator: a privileged policy that scoops like a careful teleoperator.

It reads the simulator's ground truth (``Observation.privileged``), never the images:

1. Food mask: the particles, seen from above, rasterised on a grid over the bowl (2 mm cells),
   with the food surface height per cell.
2. Scoop point: the paper's interior-point search with local density and a boundary margin
   (``policies.geometry.scoop_point``) on the food that lies thick, restricted to where the dish
   and a drag fit inside the wall along the heading; for each of four headings off the radial
   line from the robot base, the one whose drag sweeps the most food wins.
3. Path of the spoon tip, planned once per scoop: approach above the entry point, descend tip
   first into the food, drag through it while the dish levels out, scoop up, lift, hold. The
   depth follows the local food surface, so the spoon goes deeper as the bowl empties.
4. Motion adapts to the physical property: liquids enter shallower and are lifted slower and
   level; semi-solids enter steeper to cut the cohesive mass; granular food is dragged fastest,
   on to the far wall, and scooped up against it (WALL_SCOOP_*).
5. Where the handle or wrist would come within HANDLE_CLEARANCE_M of the rim, the dish is
   tipped further down (the handle steepens), planned as a smooth profile along the scoop.
6. Each policy tick outputs the joint target that reaches the pose planned one policy period
   ahead, by UR3e closed-form IK (the solution nearest the previous target, never another
   arm branch: an unreachable pose holds the last target).

Seeded variability (entry offset, depth, pitch, direction, timing) makes the demonstrations
differ like a teleoperator's do.

``follow_anchor=True`` (the ``expert_anchored`` policy, ``imrl-record``'s): steps 1-2 are replaced by
the anchor and heading the anchored policy measures in the scoop's first environment frame
(``policies.scene_anchor``), so every demo scoops exactly where training anchors it; the rest is
planned from the ground truth as above.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.sim.bowls import BowlGeometry
from imrl_ctrl.sim.planning import chord, food_grid, heading, room_along, spoon_clearance, tip_params, tip_pose
from imrl_ctrl.sim.privileged import SimPrivileged
from imrl_ctrl.sim.robot import DISH_TIP_FROM_BACK_M, SPOON_DISH_HALF_WIDTH_M, T_TOOL0_TIP, IKError, ik_closest
from imrl_ctrl.types import JointTarget, Observation, frozen_array
from policies.geometry import EmptyMaskError, ScoopPoint, scoop_point
from policies.scene_anchor import ScoopAnchor, scoop_anchor
from policies.segmentation import ClassicalSegmenter

DEFAULT_HEADING_OFFSET_DEG = 45.0  # preferred scoop heading off the radial line from the base [deg]
THICK_FOOD_M = 0.016  # food at least this high over the floor is worth a scoop [m]
HEADING_OFFSETS_DEG = (25.0, 45.0, 65.0, 85.0)  # scoop headings off the radial line from the base [deg]
DISH_HALF_WIDTH_M = SPOON_DISH_HALF_WIDTH_M + 0.002  # half the dish's width plus 2 mm [m]
ROOM_BEHIND_M = 0.045  # free chord behind the scoop point, for the dish at entry [m]
ROOM_AHEAD_M = 0.035  # free chord ahead of it, for the drag and the far-wall margin [m]
#: the lowest a scoop's tip is planned over the bowl's floor [m]. The dish drags 3 mm above it and
#: its 1.5 mm floor plate then keeps 5 mm off the bowl's floor (the layer certifies 2.5 mm:
#: margins.spoon_m + tracking_envelope_m). At 5 mm (before) the lip met a last single layer of 10 mm
#: cereal at its middle and pushed it aside: 15.0 against 17.0 % AFS in 10 scoops (2 runs each)
LOWEST_SCOOP_M = 0.0035
DISH_CLEARANCE_M = 0.006  # the planned dish stays this far from the bowl's walls and floor [m]
#: A wall scoop (granular food): each drag pushes pieces against the far wall, where a dish that
#: scoops up 16 mm short of it cannot reach them (about 30 % of the cereal from the second scoop
#: on). So the drag goes on towards the wall, then the tip rises WALL_SCOOP_RISE_M there (more
#: where the dish's back would come near the floor) while the dish tips up to WALL_SCOOP_PITCH_DEG,
#: and the pile rolls into it against the wall. The drag goes on at most WALL_SCOOP_MAX_M, and only
#: as far as the dish (along the drag, the rise and the scoop-up after it) keeps
#: WALL_SCOOP_CLEARANCE_M from the bowl: 1 mm over the layer's certified 2.5 mm (margins.spoon_m +
#: tracking_envelope_m), so the layer need not cut the plan short. On the validation seeds it goes
#: on 3-7 mm, and cereal's 10-scoop AFS rises from 16.7 to 19.8 % (6 runs each). Where the handle
#: would come near the rim, _handle_safe_pitch takes part of the tip-up back (in the white bowl the
#: dish tips up to -2 to -6.5 deg at the wall, not -20)
WALL_SCOOP_MAX_M = 0.013
WALL_SCOOP_RISE_M = 0.012
WALL_SCOOP_PITCH_DEG = -20.0
WALL_SCOOP_CLEARANCE_M = 0.0035
MAX_IK_STEP_RAD = 0.4  # a target farther than this from the previous one would flip the arm's branch
EXTRA_PITCH_DT_S = 0.05  # sampling of the handle's extra-pitch profile along a plan [s]
EXTRA_PITCH_WINDOW_S = 0.25  # half-width of its widening and smoothing windows [s]
HANDLE_CLEARANCE_M = 0.006  # the handle and wrist, which lag their plan more than the tip does [m]


@dataclass(frozen=True)
class Style:
    """How a food is scooped; angles are the dish pitch (tip down > 0) [deg], times [s]."""

    entry_pitch_deg: float
    drag_end_pitch_deg: float
    carry_pitch_deg: float
    depth_m: float
    drag_len_m: float
    approach_s: float
    descend_s: float
    drag_s: float
    scoop_up_s: float
    lift_s: float
    far_wall_m: float = 0.016  # the drag ends with the tip this far from the far wall [m]
    wall_scoop: bool = False  # after the drag, scoop up against the far wall (WALL_SCOOP_*)


STYLES: dict[str, Style] = {
    "granular": Style(25.0, 2.0, -8.0, 0.016, 0.055, 1.5, 1.0, 1.2, 0.8, 1.0, wall_scoop=True),
    "liquid": Style(20.0, 0.0, -6.0, 0.015, 0.040, 1.5, 1.2, 1.4, 1.0, 2.0),
    # semi-solids: enter steep to cut the cohesive mass, lift slowly
    "semi_solid": Style(35.0, 2.0, -10.0, 0.020, 0.040, 1.5, 1.2, 1.6, 1.0, 1.8),
    "mixture": Style(22.0, 0.0, -8.0, 0.013, 0.042, 1.5, 1.2, 1.4, 1.0, 1.8),
}


@dataclass(frozen=True)
class Waypoint:
    """Spoon tip at ``p`` (3,) [m] (world), dish pitch ``pitch_rad`` and heading ``yaw_rad`` (of the
    dish's forward axis in the horizontal plane), reached at ``t`` [s] after plan start."""

    t: float
    p: NDArray[np.float64]
    pitch_rad: float
    phase: str
    yaw_rad: float = 0.0

    @property
    def u(self) -> NDArray[np.float64]:
        return heading(self.yaw_rad)


class ScriptedExpert:
    """The privileged demonstrator, behind the same Policy protocol as a learned policy."""

    name = "expert"

    def __init__(
        self,
        policy_period_s: float = 0.1,
        seed: int = 0,
        heading_offset_deg: float = DEFAULT_HEADING_OFFSET_DEG,
        *,
        follow_anchor: bool = False,
    ) -> None:
        self.period_s = policy_period_s
        # follow_anchor: scoop at the anchor and heading the anchored policy measures in the first
        # environment frame (policies.scene_anchor), so a demo's path is exactly anchored there; its
        # own privileged search only where that frame shows no food (demos for imrl-record)
        self.follow_anchor = follow_anchor
        self.needs_frames = follow_anchor
        self.heading_offset_deg = heading_offset_deg
        self.rng = np.random.default_rng(seed)
        self._plan: list[Waypoint] = []
        self._t0 = 0.0
        self._q_prev: NDArray[np.float64] | None = None
        self._t_prev = 0.0  # the plan time [s] that _q_prev reaches
        self._extra_t = np.zeros(1)
        self._extra = np.zeros(1)
        self.heading_used_deg = heading_offset_deg
        self.relaxed = ""  # which fallback of the scoop-point search found the last point
        self.plan_info: dict[str, object] = {}  # what the last plan chose (for logs and recorders)
        self.margin_relaxed = False

    def reset(self, *, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._plan = []
        self._q_prev = None
        self._extra_t = np.zeros(1)
        self._extra = np.zeros(1)

    # --- planning ------------------------------------------------------------------------------
    @staticmethod
    def _best_heading(
        bowl: BowlGeometry,
        origin: NDArray[np.float64],
        centres: NDArray[np.float64],
        food_depth: NDArray[np.float64],
        candidates: NDArray[np.bool_],
        search_mask: NDArray[np.bool_],
        yaws: list[float],
        need_room: bool,
    ) -> tuple[float, ScoopPoint] | None:
        """The heading (and its interior scoop point) whose drag sweeps the most food.

        For each heading the scoop point is the paper's interior-point search; the heading is then
        chosen by the food the dish would sweep through it (the depth of food, ``food_depth``
        (H, W) [m], summed over the drag's corridor), so a drag across an emptied patch loses to
        one through full food. Earlier yaws win ties.
        """
        best: tuple[float, float, ScoopPoint] | None = None
        for yaw in yaws:
            u = heading(yaw)[:2]
            fits = candidates.copy()
            if need_room:
                cells = centres[fits] - origin[:2]  # only the candidates: the check costs per point
                room = room_along(bowl, cells, -u, ROOM_BEHIND_M, DISH_HALF_WIDTH_M)
                room &= room_along(bowl, cells, u, ROOM_AHEAD_M, DISH_HALF_WIDTH_M)
                fits[fits] = room
            try:
                cand = scoop_point(search_mask, r=9, m=4.0, valid=fits)
            except EmptyMaskError:
                continue
            p = centres[cand.row, cand.col]
            a, b = p - 0.02 * u, p + 0.025 * u  # about where the dish sweeps
            rel = centres - a
            lam = np.clip((rel @ (b - a)) / float((b - a) @ (b - a)), 0.0, 1.0)
            off = np.linalg.norm(centres - (a + lam[..., None] * (b - a)), axis=-1)
            swept = float(food_depth[off < 0.015].sum())
            score = swept * (0.5 if cand.margin_relaxed else 1.0)
            if best is None or score > best[0] * (1.0 + 1e-6):
                best = (score, yaw, cand)
        return None if best is None else (best[1], best[2])

    def _plan_scoop(self, obs: Observation, priv: SimPrivileged) -> list[Waypoint]:
        rng = self.rng
        bowl, origin = priv.bowl, priv.bowl_origin_m
        style = STYLES[priv.food.property]
        # heading: the operator scoops along one of several headings 25-85 deg off the radial line
        # from the robot base (straight out along it the wrist comes too close to the base axis):
        # the one whose drag sweeps the most food, ties to the nearest to heading_offset_deg
        mask, height, centres, fits0 = food_grid(priv)
        # search where the food lies thick (a single layer on the floor barely fills a spoon) and
        # where the dish and a drag fit along the heading; where that finds nothing, first all
        # food, then without the room rule (``self.relaxed`` says which search found the point)
        floor_z = origin[2] + bowl.inner_bottom_z_m
        food_depth = np.maximum(np.nan_to_num(height, nan=floor_z) - floor_z, 0.0)
        thick = mask & (food_depth > THICK_FOOD_M)
        radial = float(np.arctan2(origin[1], origin[0]))
        yaws = [
            radial + np.deg2rad(off + rng.uniform(-5.0, 5.0))
            for off in sorted(HEADING_OFFSETS_DEG, key=lambda o: abs(o - self.heading_offset_deg))
        ]
        anchor = self._measured_anchor(obs) if self.follow_anchor else None
        if anchor is not None:  # the anchored policy's point and heading, with an operator's scatter
            yaw = anchor.heading_rad + np.deg2rad(rng.uniform(-5.0, 5.0))
            p_xy = np.asarray(anchor.point_m[:2], dtype=np.float64) + rng.normal(0.0, 0.002, 2)
            self.relaxed, self.margin_relaxed = "anchor", False
        else:
            found = None
            for relaxed, search_mask, need_room in (
                ("", thick, True), ("thin_food", mask, True), ("no_room", mask, False)
            ):
                found = self._best_heading(
                    bowl, origin, centres, food_depth, fits0 & search_mask, search_mask, yaws, need_room
                )
                if found is not None:
                    self.relaxed = relaxed
                    break
            if found is None:
                raise EmptyMaskError("the expert cannot scoop: no food left where the spoon fits inside the bowl")
            yaw, sp = found
            self.margin_relaxed = sp.margin_relaxed
            p_xy = centres[sp.row, sp.col] + rng.normal(0.0, 0.002, 2)
        self.heading_used_deg = float(np.rad2deg(yaw - radial))
        u = heading(yaw)
        drag = style.drag_len_m * rng.uniform(0.9, 1.1)
        pitch_in = np.deg2rad(style.entry_pitch_deg + rng.uniform(-3.0, 3.0))
        pitch_end = np.deg2rad(style.drag_end_pitch_deg)
        # the chord of the bowl through the scoop point along u: [s_near, s_far] from p_xy [m]
        s_near, s_far = chord(bowl, p_xy - origin[:2], u[:2])
        # at entry the dish trails the tip: its back must clear the near wall; the tip stops
        # style.far_wall_m short of the far wall
        s_in = max(-0.4 * drag, s_near + DISH_TIP_FROM_BACK_M * np.cos(pitch_in) + 0.004)
        probe_z = origin[2] + bowl.inner_bottom_z_m + 0.010  # as deep as the spoon ever goes

        z_rim = origin[2] + bowl.rim_height_m
        pitch_carry = np.deg2rad(style.carry_pitch_deg)

        def clear(s: float, pitch: float) -> bool:
            T = tip_pose(np.array([*(p_xy + s * u[:2]), probe_z]), u, pitch)
            return spoon_clearance(T, bowl, origin, part="dish") >= DISH_CLEARANCE_M

        def clear_rising(s: float) -> bool:
            """The dish clears the wall all along the scoop-up from the end of the drag."""
            for f in (0.0, 0.25, 0.5, 0.75, 1.0):
                xy = p_xy + (s - 0.004 * f) * u[:2]
                T = tip_pose(
                    np.array([*xy, probe_z + f * (z_rim + 0.012 - probe_z)]),
                    u,
                    pitch_end + f * (pitch_carry - pitch_end),
                )
                if spoon_clearance(T, bowl, origin, part="dish") < DISH_CLEARANCE_M:
                    return False
            return True

        # move the entry forward until the whole spoon clears the bowl there, and the exit back
        # until the levelled dish (its corners too: the wall is round) clears the far wall
        while not clear(s_in, pitch_in) and s_in < s_far - 0.02:
            s_in += 0.001
        s_out = min(s_in + drag, s_far - style.far_wall_m)
        while not clear_rising(s_out) and s_out > s_in + 0.01:
            s_out -= 0.001
        entry_xy = p_xy + s_in * u[:2]
        exit_xy = p_xy + max(s_out, s_in + 0.01) * u[:2]
        # the food surface along the path (40th percentile of the food height within 12 mm of the drag
        # segment), and the depth below it
        seg = exit_xy - entry_xy
        lam = np.clip(((centres - entry_xy) @ seg) / max(float(seg @ seg), 1e-12), 0.0, 1.0)
        dist = np.linalg.norm(centres - (entry_xy + lam[..., None] * seg), axis=-1)
        corridor = (dist < 0.012) & mask
        surface = float(np.percentile(height[corridor], 40)) if corridor.any() else float(np.nanmax(height))
        floor = origin[2] + bowl.inner_bottom_z_m
        # deeper as the bowl empties: the food settles into a thinner layer that must be undercut
        fullness = float(np.clip((surface - floor) / bowl.config.depth_m, 0.0, 1.0))
        depth = style.depth_m * (1.0 + 0.5 * (1.0 - fullness)) * rng.uniform(0.85, 1.15)
        z_scoop = max(surface - depth, floor + LOWEST_SCOOP_M)
        self.plan_info = {
            "scoop_point_xy_m": p_xy.tolist(),
            "heading_deg": self.heading_used_deg,
            "search": self.relaxed or "thick",
            "surface_z_m": surface,
            "scoop_z_m": z_scoop,
            "fullness": fullness,
        }
        ts = rng.uniform(0.92, 1.08)
        t = 0.0
        tip_now = tip_params(obs.q)  # x, y, z, pitch, yaw
        wps = [Waypoint(0.0, tip_now[:3], float(tip_now[3]), "start", float(tip_now[4]))]

        def add(dt: float, xy: NDArray[np.float64], z: float, pitch: float, phase: str) -> None:
            nonlocal t
            t += dt * ts
            wps.append(Waypoint(t, np.array([xy[0], xy[1], z]), float(pitch), phase, float(yaw)))

        add(style.approach_s, entry_xy, z_rim + 0.03, pitch_in, "approach")
        add(style.descend_s, entry_xy, z_scoop + 0.002, pitch_in, "descend")
        add(style.drag_s, exit_xy, z_scoop + 0.003, pitch_end, "drag")
        wall = 0.0
        if style.wall_scoop:  # the drag goes on to the wall, the tip rises there as the dish tips up
            wall = self._wall_scoop_reach(exit_xy, u, z_scoop + 0.003, pitch_end, z_rim, pitch_carry, bowl, origin)
        self.plan_info["wall_scoop_m"] = wall
        if wall > 0.0:
            wall_xy, wall_pitch = exit_xy + wall * u[:2], np.deg2rad(WALL_SCOOP_PITCH_DEG)
            drag_len = max(float(np.linalg.norm(exit_xy - entry_xy)), 0.01)
            add(style.drag_s * wall / drag_len, wall_xy, z_scoop + 0.003, pitch_end, "drag")  # at the drag's speed
            z_wall = self._wall_scoop_z(z_scoop + 0.003, bowl, origin)
            add(0.5 * style.scoop_up_s, wall_xy, z_wall, wall_pitch, "scoop_up")
            add(0.7 * style.scoop_up_s, wall_xy - 0.004 * u[:2], z_rim + 0.012, pitch_carry, "scoop_up")
        else:
            add(style.scoop_up_s, exit_xy - 0.004 * u[:2], z_rim + 0.012, pitch_carry, "scoop_up")
        # lift back over the middle of the bowl, so whatever falls off the spoon falls into it
        add(style.lift_s, exit_xy - 0.025 * u[:2], z_rim + 0.10, pitch_carry, "lift")
        # where a waypoint brings the handle or wrist too near the rim, plan the dish tipped
        # further down there (the handle steepens and rises)
        wps = [
            Waypoint(w.t, w.p, self._handle_safe_pitch(w.p, w.u, w.pitch_rad, priv), w.phase, w.yaw_rad) for w in wps
        ]
        self._plan = wps
        self._plan_extra_pitch(priv)
        return wps

    @staticmethod
    def _wall_scoop_z(z_drag: float, bowl: BowlGeometry, origin: NDArray[np.float64]) -> float:
        """The tip's height at the wall [m]: WALL_SCOOP_RISE_M over the drag, and high enough that the
        tipped-up dish's back keeps WALL_SCOOP_CLEARANCE_M and 2 mm (its points are 1 mm spheres)
        over the floor."""
        floor = origin[2] + bowl.inner_bottom_z_m
        back_below = DISH_TIP_FROM_BACK_M * np.sin(np.deg2rad(-WALL_SCOOP_PITCH_DEG))
        return max(z_drag - 0.003 + WALL_SCOOP_RISE_M, floor + WALL_SCOOP_CLEARANCE_M + 0.002 + back_below)

    @staticmethod
    def _wall_scoop_reach(
        exit_xy: NDArray[np.float64],
        u: NDArray[np.float64],
        z_drag: float,
        pitch_end: float,
        z_rim: float,
        pitch_carry: float,
        bowl: BowlGeometry,
        origin: NDArray[np.float64],
    ) -> float:
        """How far past the drag's end the wall scoop can take the tip [m] (0 where not at all):
        the dish keeps WALL_SCOOP_CLEARANCE_M along the move up to the wall and the rise after it."""
        wall_pitch = np.deg2rad(WALL_SCOOP_PITCH_DEG)
        z_wall = ScriptedExpert._wall_scoop_z(z_drag, bowl, origin)

        def pose_ok(xy: NDArray[np.float64], z: float, pitch: float) -> bool:
            T = tip_pose(np.array([xy[0], xy[1], z]), u, pitch)
            return spoon_clearance(T, bowl, origin, part="dish") >= WALL_SCOOP_CLEARANCE_M

        def path_ok(a: float) -> bool:
            at_wall = exit_xy + a * u[:2]
            for f in (0.25, 0.5, 0.75, 1.0):
                if not (
                    pose_ok(exit_xy + f * a * u[:2], z_drag, pitch_end)  # the drag goes on
                    and pose_ok(at_wall, z_drag + f * (z_wall - z_drag), pitch_end + f * (wall_pitch - pitch_end))
                    and pose_ok(
                        at_wall - 0.004 * f * u[:2],
                        z_wall + f * (z_rim + 0.012 - z_wall),
                        wall_pitch + f * (pitch_carry - wall_pitch),
                    )
                ):
                    return False
            return True

        reach = 0.0
        while reach + 0.001 <= WALL_SCOOP_MAX_M + 1e-9 and path_ok(reach + 0.001):
            reach += 0.001
        return reach

    @staticmethod
    def _measured_anchor(obs: Observation) -> ScoopAnchor | None:
        """The anchor the anchored policy's training computes from this scoop's first environment
        frame (the depth as a demo stores it, float16), or None where it sees no food."""
        f = obs.frames
        if f is None or f.env_depth is None or f.env_camera is None:
            raise ValueError("the expert follows the anchor only with the environment camera's RGB-D frames")
        depth = np.asarray(f.env_depth).astype(np.float16).astype(np.float32)
        return scoop_anchor(np.asarray(f.env), depth, f.env_camera.K, f.env_camera.T_base_cam, ClassicalSegmenter())

    def _plan_extra_pitch(self, priv: SimPrivileged) -> None:
        """Between waypoints too: the extra dish pitch the handle needs, sampled along the plan,
        widened (a running max) and smoothed (a running mean) so that it starts early and grows
        gently: a correction switched on within one tick makes the joints reverse faster than
        their acceleration limit lets the setpoint follow, and the spoon swerves."""
        t_end = self._plan[-1].t
        ts = np.arange(0.0, t_end + EXTRA_PITCH_DT_S, EXTRA_PITCH_DT_S)
        need = np.zeros(ts.size)
        for k, t in enumerate(ts):
            p, pitch, yaw, _ = self._interpolate(float(t))
            need[k] = self._handle_safe_pitch(p, heading(yaw), pitch, priv) - pitch
        w = round(EXTRA_PITCH_WINDOW_S / EXTRA_PITCH_DT_S)
        padded = np.pad(need, w, mode="edge")
        widened = np.array([padded[k : k + 2 * w + 1].max() for k in range(ts.size)])
        padded = np.pad(widened, w, mode="edge")
        kernel = np.ones(2 * w + 1) / (2 * w + 1)
        self._extra_t, self._extra = ts, np.convolve(padded, kernel, mode="valid")

    def _handle_safe_pitch(
        self, p: NDArray[np.float64], u: NDArray[np.float64], pitch: float, priv: SimPrivileged
    ) -> float:
        for _ in range(30):
            if spoon_clearance(tip_pose(p, u, pitch), priv.bowl, priv.bowl_origin_m, "handle") >= HANDLE_CLEARANCE_M:
                break
            pitch += np.deg2rad(1.5)
        return pitch

    # --- acting --------------------------------------------------------------------------------------
    @property
    def plan_duration_s(self) -> float:
        return self._plan[-1].t if self._plan else 0.0

    def act(self, obs: Observation) -> JointTarget:
        priv = obs.privileged
        if not isinstance(priv, SimPrivileged):
            raise TypeError("the scripted expert needs the simulator's ground truth (sim backend only)")
        if not self._plan:
            self._plan = self._plan_scoop(obs, priv)
            self._t0 = obs.t
            self._q_prev = obs.q.copy()
            self._t_prev = 0.0
        t_rel = obs.t - self._t0 + self.period_s  # aim where the plan is one policy period ahead
        q_near = self._q_prev if self._q_prev is not None else obs.q
        # Solved along the plan, one policy period at a time from the last target: each IK keeps to
        # the branch of the one before (MAX_IK_STEP_RAD). In simulated time an act comes every
        # period and this is one solve; in real time a slow act (this plan took 0.6 s on a loaded
        # machine) skips ahead, and one solve across the gap was refused as a branch flip, after
        # which every target stayed at the first and the arm never moved.
        steps = max(1, math.ceil((t_rel - self._t_prev) / self.period_s - 1e-9))
        for k in range(1, steps + 1):
            t_k = t_rel if k == steps else self._t_prev + (t_rel - self._t_prev) * k / steps
            p, pitch, yaw, phase = self._interpolate(t_k)
            T = tip_pose(p, heading(yaw), pitch + float(np.interp(t_k, self._extra_t, self._extra)))
            try:
                q_near = ik_closest(T, T_TOOL0_TIP, q_near, max_step_rad=MAX_IK_STEP_RAD)
            except IKError:
                break  # out of reach: hold the last target (the executor still validates it)
            self._t_prev = t_k
        q = q_near
        self._q_prev = q
        done = t_rel - self.period_s >= self.plan_duration_s
        return JointTarget(t_obs=obs.t, q=frozen_array(q, (6,)), phase="hold" if done else phase, done=done)

    def _interpolate(self, t_rel: float) -> tuple[NDArray[np.float64], float, float, str]:
        """Tip position (3,) [m], pitch [rad], yaw [rad] and phase of the plan at t_rel [s]."""
        wps = self._plan
        last = wps[-1]
        if t_rel >= last.t:
            return last.p, last.pitch_rad, last.yaw_rad, last.phase
        for a, b in itertools.pairwise(wps):
            if t_rel < b.t:
                s = (t_rel - a.t) / max(b.t - a.t, 1e-9)
                s = s * s * (3.0 - 2.0 * s)  # smoothstep: zero velocity at each waypoint
                dyaw = (b.yaw_rad - a.yaw_rad + np.pi) % (2 * np.pi) - np.pi  # the short way round
                return (
                    a.p + s * (b.p - a.p),
                    a.pitch_rad + s * (b.pitch_rad - a.pitch_rad),
                    a.yaw_rad + s * dyaw,
                    b.phase,
                )
        return last.p, last.pitch_rad, last.yaw_rad, last.phase
