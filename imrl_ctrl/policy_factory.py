"""Which policy a run uses: ``bundled`` (the trained IMRL policy shipped in the package, the
default), ``expert`` (the scripted demonstrator), ``expert_anchored`` (the demonstrator scooping at
the anchor and heading the anchored policy measures: ``imrl-record``'s), or a policy checkpoint
folder written by ``imrl-train`` (``OUT/bc/policy``; a Vis baseline's primitive: ``imrl-train --stage
vis``, ``OUT/policy``)."""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from imrl_ctrl.config import ConfigError
from imrl_ctrl.sim.expert import MAX_IK_STEP_RAD, ScriptedExpert
from imrl_ctrl.sim.metrics import FALLBACK_PHASE
from imrl_ctrl.sim.planning import heading, joints_for_tip, spoon_points, tip_params, tip_pose
from imrl_ctrl.sim.robot import IKError
from imrl_ctrl.types import JointTarget, Observation, Policy, frozen_array

#: the expert that scoops where the anchored policy's anchor and heading say (demos for it)
EXPERT_ANCHORED = "expert_anchored"
#: where the tip pose has no IK solution on the branch, these fractions of the way there are tried
IK_FRACTIONS = (1.0, 0.5, 0.25, 0.125)
#: the handle bound: where the handle or wrist would come within HANDLE_CLEARANCE_M of the estimated
#: rim, the dish is tipped further down in steps of HANDLE_PITCH_STEP_RAD, at most HANDLE_PITCH_MAX_RAD
#: more (the expert's rule, on the bowl as the camera estimates it: round, its wall top this wide).
#: The clearance is the layer's certified margin (1 mm and the 1.5 mm tracking envelope) and a
#: little, not the expert's 6 mm: the estimated radius is 1.6 mm short in the seen bowl, and at 6 mm
#: the bound tipped demonstrated poses at the floor, which the policy then held instead of lifting
HANDLE_CLEARANCE_M = 0.004
HANDLE_PITCH_STEP_RAD = float(np.deg2rad(1.5))
HANDLE_PITCH_MAX_RAD = float(np.deg2rad(45.0))
RIM_TOP_WIDTH_M = 0.01
#: the extra pitch goes away at most this fast per target, so the handle does not drop back onto
#: the rim the moment it clears it, and the joints never reverse within one tick [rad]
HANDLE_PITCH_RELEASE_RAD = float(np.deg2rad(1.5))
#: the stall rule: where the measured tip has moved less than STALL_MOVE_M over the last STALL_STEPS
#: policy steps, within STALL_RIM_BAND_M over the estimated rim or below it, while the target lies
#: more than STALL_GAP_M lower and more than STALL_GAP_M away horizontally, the target is held at the
#: tip's height: across first, then down. The layer brakes a path that would bring the dish's back
#: down onto the rim, and the network, seeing the same state, asks for the same target again
STALL_STEPS = 5
STALL_MOVE_M = 0.001
STALL_GAP_M = 0.005
STALL_RIM_BAND_M = 0.03


def rim_clearance(pts: Any, radii: Any, centre_xy: Any, radius_m: float, rim_z_m: float) -> float:
    """Smallest distance [m] from spheres (pts (n, 3) [m], radii (n,) [m]) to a round bowl's wall as
    a perception estimate gives it (centre_xy (2,) [m], the inner radius at the rim [m], the rim's
    height [m]): its top ``RIM_TOP_WIDTH_M`` wide, vertical below it. Negative where one meets it."""
    p = np.asarray(pts, dtype=np.float64)
    d = np.linalg.norm(p[:, :2] - np.asarray(centre_xy, dtype=np.float64), axis=1)
    inner, outer = radius_m - d, d - radius_m - RIM_TOP_WIDTH_M  # > 0: over the cavity, outside the bowl
    gap = np.maximum(np.maximum(inner, outer), 0.0)  # horizontal distance to the wall top
    above = np.hypot(gap, p[:, 2] - rim_z_m)
    below = np.where(inner > 0.0, inner, np.where(outer > 0.0, outer, -np.minimum(-inner, -outer)))
    return float(np.min(np.where(p[:, 2] >= rim_z_m, above, below) - np.asarray(radii, dtype=np.float64)))


def handle_safe_pitch(tip: Any, centre_xy: Any, radius_m: float, rim_z_m: float) -> float:
    """The dish pitch [rad] for the tip pose ``tip`` (x, y, z, pitch, yaw) at which the handle and
    wrist keep ``HANDLE_CLEARANCE_M`` from the estimated rim: its own pitch where they do, else tipped
    further down (the tip stays put, the handle steepens and rises) one step at a time, at most
    ``HANDLE_PITCH_MAX_RAD`` more; where none of those keeps it, the one that keeps the most (the
    safety layer still certifies the motion). The scripted expert's rule, on the bowl as perceived."""
    x, y, z, pitch, yaw = (float(v) for v in tip)
    u, p = heading(yaw), np.array([x, y, z])
    best, best_clear = pitch, -np.inf
    for k in range(round(HANDLE_PITCH_MAX_RAD / HANDLE_PITCH_STEP_RAD) + 1):
        pk = pitch + k * HANDLE_PITCH_STEP_RAD
        clear = rim_clearance(*spoon_points(tip_pose(p, u, pk), "handle"), centre_xy, radius_m, rim_z_m)
        if clear >= HANDLE_CLEARANCE_M:
            return pk
        if clear > best_clear:
            best, best_clear = pk, clear
    return best


class PolicySpecError(ConfigError):
    """The policy named cannot be built; the message says what to pass instead."""


class LearnedPolicy:
    """The Policy protocol over ``policies.runtime.BCRuntime``: the newest eye-in-hand frame, the
    environment frame and the measured joint positions in, the next joint target out.

    An anchored runtime answers with the spoon tip's next pose; it is turned into the joint target
    here, by the UR3e's closed-form IK on the arm branch of the last target (a pose out of reach,
    or reachable only on another branch, moves the tip part of the way, or else holds the last
    target: the executor still validates it).
    Before the IK, the handle bound (``handle_safe_pitch``) tips the dish further down where the
    handle or wrist would pass the bowl's rim, as the anchor estimates it, closer than
    ``HANDLE_CLEARANCE_M``: the scripted expert's rule, which the network does not always reproduce
    (a drag far off radial brought the handle to the rim, and the layer braked every plan).
    It also gets the environment camera's depth and calibration and the tip's pose at q (FK)."""

    needs_frames = True

    def __init__(self, runtime: Any, name: str) -> None:
        self.runtime = runtime
        self.name = name
        self.last_progress = 0.0
        self.ik_holds = 0  # anchored: steps whose tip pose had no IK solution on the branch
        self.handle_pitch_max_deg = 0.0  # anchored: the most the handle bound tipped the dish this scoop
        self.stall_holds = 0  # anchored: targets the stall rule held at the tip's height this scoop
        self._q_last: Any = None
        self._extra_pitch = 0.0
        self._tips: deque[Any] = deque(maxlen=STALL_STEPS)
        self._hold_z: float | None = None

    def reset(self, *, seed: int | None = None) -> None:
        self.runtime.reset(seed=seed)
        self._q_last = None
        self._extra_pitch = 0.0
        self.handle_pitch_max_deg = 0.0
        self.stall_holds = 0
        self._tips.clear()
        self._hold_z = None

    def runtime_inputs(self, obs: Observation) -> dict[str, Any]:
        """What ``BCRuntime.act`` takes from an observation, except the time."""
        f = obs.frames
        if f is None:
            raise ValueError("the learned policy needs camera frames; the observer was built without them")
        args: dict[str, Any] = {"wrist_rgb": f.wrist[-1], "env_rgb": f.env, "q": obs.q}
        if getattr(self.runtime, "anchored", False):
            cam = f.env_camera
            args.update(env_depth=f.env_depth, env_camera=None if cam is None else (cam.K, cam.T_base_cam),
                        tip=tip_params(obs.q))
        return args

    def act(self, obs: Observation) -> JointTarget | None:
        inputs = self.runtime_inputs(obs)
        a = self.runtime.act(t=obs.t, **inputs)
        self.last_progress = a.progress
        if a.tip_target is not None:
            q_near = self._q_last if self._q_last is not None else obs.q
            self._tips.append(np.asarray(inputs["tip"][:3], dtype=np.float64))
            q = self._toward(self._handle_bound(self._stall_rule(a.tip_target)), q_near)
        else:
            q = a.q_target
        self._q_last = np.array(q, dtype=np.float64)
        phase = FALLBACK_PHASE if getattr(self.runtime, "fallback", None) else "bc"  # bc.model.fallback_scoop
        return JointTarget(t_obs=obs.t, q=frozen_array(q, (6,)), phase=phase, done=a.done)

    def _stall_rule(self, tip_target: Any) -> Any:
        """The tip target held at the measured tip's height where the tip has stalled near the rim
        while the target lies lower and off to the side (the constants' comment says why); the
        network's target otherwise. Unchanged where the anchor has no bowl estimate."""
        target = np.array(tip_target, dtype=np.float64)
        anchor = getattr(self.runtime, "anchor", None)
        if anchor is None or anchor.centre_m is None or len(self._tips) < STALL_STEPS:
            return target
        tips = np.stack(self._tips)
        tip = tips[-1]
        blocked = target[2] < tip[2] - STALL_GAP_M and float(np.linalg.norm(target[:2] - tip[:2])) > STALL_GAP_M
        if self._hold_z is None:
            stalled = float(np.max(np.linalg.norm(tips - tip, axis=1))) < STALL_MOVE_M
            if stalled and blocked and tip[2] < anchor.rim_z_m + STALL_RIM_BAND_M:
                self._hold_z = float(tip[2])
        elif not blocked:  # across: the network's target again
            self._hold_z = None
        if self._hold_z is not None:
            target[2] = max(target[2], self._hold_z)
            self.stall_holds += 1
        return target

    def _handle_bound(self, tip_target: Any) -> Any:
        """The tip target with the dish tipped down as far as the handle needs over the estimated rim
        (``handle_safe_pitch``); the extra pitch is released gently (``HANDLE_PITCH_RELEASE_RAD`` a
        target). Unchanged where the anchor has no bowl estimate."""
        anchor = getattr(self.runtime, "anchor", None)
        target = np.array(tip_target, dtype=np.float64)
        if anchor is None or anchor.centre_m is None or anchor.radius_m <= 0.0:
            return target
        need = handle_safe_pitch(target, anchor.centre_m, anchor.radius_m, anchor.rim_z_m) - target[3]
        self._extra_pitch = max(need, self._extra_pitch - HANDLE_PITCH_RELEASE_RAD)
        self.handle_pitch_max_deg = max(self.handle_pitch_max_deg, float(np.rad2deg(self._extra_pitch)))
        target[3] += self._extra_pitch
        return target

    def _toward(self, tip_target: Any, q_near: Any) -> Any:
        """Joints for the tip pose on q_near's branch; where it has none, for the pose a half, a
        quarter or an eighth of the way there from the last target's (a target beyond reach still
        moves the tip toward it); where none of those either, q_near (a hold)."""
        target = np.asarray(tip_target, dtype=np.float64)
        tip_near: Any = None  # q_near's tip pose: forward kinematics only once the full pose failed
        for f in IK_FRACTIONS:
            if f < 1.0 and tip_near is None:
                tip_near = tip_params(np.asarray(q_near, dtype=np.float64))
            pose = target if f == 1.0 else tip_near + f * (target - tip_near)
            try:
                return joints_for_tip(pose, q_near, MAX_IK_STEP_RAD)
            except IKError:
                continue
        self.ik_holds += 1
        return q_near

    @property
    def plan_info(self) -> dict[str, Any]:
        """What the run's events record about each scoop (an anchored policy: its anchor too)."""
        info: dict[str, Any] = {"scoop_point_found": self.runtime.scoop_point_found, "progress": self.last_progress}
        anchor = getattr(self.runtime, "anchor", None)
        if getattr(self.runtime, "anchored", False) and anchor is not None:
            from policies.scene_anchor import food_depth_m

            info.update(anchor_m=[round(float(v), 4) for v in anchor.point_m], rim_gap_m=round(anchor.rim_gap_m, 4),
                        bowl_radius_m=round(anchor.radius_m, 4),
                        heading_deg=round(float(np.rad2deg(anchor.heading_rad)), 1), ik_holds=self.ik_holds,
                        handle_pitch_max_deg=round(self.handle_pitch_max_deg, 1), stall_holds=self.stall_holds,
                        food_depth_m=round(food_depth_m(anchor), 4))
            floor = getattr(self.runtime, "floor_clearance_m", None)
            if floor is not None:  # the learned policy's floor bound this scoop (bc.model.thin_food_submersion_m)
                info["floor_clearance_m"] = round(float(floor), 4)
            if getattr(self.runtime, "fallback_scoop", None) is not None:  # bc.model.fallback_scoop
                info["fallback"] = self.runtime.fallback  # None: the network's own scoop
                info["fallback_join"] = self.runtime.fallback_join
            group = getattr(self.runtime, "reference_group", None)
            if group is not None:  # bc.model.reference_scoop: which food-depth group's reference it followed
                info["reference_group"] = group
                info["reference_waits"] = int(getattr(self.runtime, "reference_waits", 0))
                lags = np.asarray(getattr(self.runtime, "tracking_lags_m", []), dtype=np.float64)
                if lags.size:  # how far the measured tip was from the last tip target, per policy step [mm]
                    info["tracking_lag_mm"] = [round(float(v) * 1000.0, 1) for v in np.percentile(lags, [50, 90, 100])]
        return info


def make_policy(spec: str, policy_hz: float, seed: int, *, sample: bool = False) -> tuple[Policy, str]:
    """The policy named by ``spec`` and a one-line description of it (printed by the commands).
    ``sample``: a learned policy samples its mixture (seeded) instead of taking the best mode's mean."""
    if spec == "expert":
        return ScriptedExpert(1.0 / policy_hz, seed), "expert (scripted demonstrator, privileged)"
    if spec == EXPERT_ANCHORED:
        return ScriptedExpert(1.0 / policy_hz, seed, follow_anchor=True), (
            "expert_anchored (scripted demonstrator, privileged, scooping at the anchor and heading the anchored "
            "policy measures)"
        )
    if spec != "bundled" and not Path(spec).exists():  # before importing torch: a typo fails fast
        raise PolicySpecError(
            f"policy {spec!r}: no such checkpoint folder; valid: 'bundled', 'expert', '{EXPERT_ANCHORED}' or a folder "
            "imrl-train wrote (OUT/bc/policy)"
        )
    from policies.checkpoint import CheckpointError
    from policies.primitive import Primitive, PrimitiveRuntime, is_primitive
    from policies.runtime import BUNDLED_POLICY, load_runtime

    path = BUNDLED_POLICY if spec == "bundled" else Path(spec)
    if is_primitive(path):
        try:
            primitive = Primitive.load(path)
        except CheckpointError as err:
            raise PolicySpecError(f"policy {spec!r}: {err}") from None
        return LearnedPolicy(PrimitiveRuntime(primitive), f"vis:{spec}"), (
            f"Vis baseline (visual information only, open loop: the demos' median scoop on the measured anchor), "
            f"{path}, {primitive.offsets.shape[0]} steps from {len(primitive.demos)} demos"
        )
    try:
        runtime = load_runtime(path, sample=sample, seed=seed)
    except CheckpointError as err:
        raise PolicySpecError(f"policy {spec!r}: {err}") from None
    mode = "sampled" if sample else "deterministic"
    where = f"bundled ({path.name}, trained on {len(runtime.train_demos)} demos)" if spec == "bundled" else str(path)
    return LearnedPolicy(runtime, f"imrl-bc:{spec}"), f"IMRL BC policy, {where}, {mode} actions"
