"""The trained IMRL policy at run time: a checkpoint folder in, one joint target per ``act`` out.

``BCRuntime`` keeps what a scoop needs between steps: the scoop point, computed once from the
first environment frame after ``reset`` (segmentation, then the interior-point search), and a ring
of the last k eye-in-hand features and joint positions (each ``act`` encodes only the newest
eye-in-hand frame and the environment frame, in one batch of two). The action is the mean of the
mixture's most likely mode, or a seeded sample (``sample=True``). It says done when the predicted
progress reaches the configured threshold, or at the latest after ``max_steps`` steps.

An anchored policy (``bc.model.action: anchored``) also measures, once per scoop, the scoop anchor:
the scoop point in metres from the environment camera's depth and calibration
(``policies.scene_anchor``), and outputs the spoon tip's next pose (x, y, z, pitch, yaw) as the
anchor plus the mixture's offset; the caller turns it into a joint target by IK
(``imrl_ctrl.policy_factory``). It takes the tip's current pose as an input too. Three pieces of
geometry from perception bound what it learned from one bowl: in a bowl smaller than the demos'
the scoop is scaled down horizontally (``_scale``), the dish's lowest point stays
``FLOOR_CLEARANCE_M`` above the estimated floor (less over thin food with
``bc.model.thin_food_submersion_m``: ``floor_clearance``), and below the rim the tip and the
dish's front corners stay ``TIP_WALL_CLEARANCE_M`` and ``FRONT_CORNER_CLEARANCE_M`` inside the
estimated wall. With ``bc.model.fallback_scoop`` a scoop the network
would end without one (it turns back, or says done, before the spoon has been below the rim) follows
the demos' median scoop instead, from where that passes the spoon (``_falls_back``).

It is pure compute on arrays (``act`` takes images and joint positions), so it knows nothing of
the executor: ``imrl_ctrl.policy_factory`` adapts it to the Policy protocol, and it runs in the
executor's policy loop, never in the servo loop.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from policies.bc import ANCHORED, TIP_DIM, PolicyModel, action_from_target, policy_model_from, target_from_action
from policies.checkpoint import CheckpointError, load_model_state, read_checkpoint
from policies.config import BCTrainConfig, RepresentationTrainConfig
from policies.data import resize, to_float
from policies.geometry import SCOOP_POINT_M_PX, SCOOP_POINT_R_PX, EmptyMaskError, scoop_point
from policies.representation import RepresentationModel
from policies.scene_anchor import (
    DISH_HALF_WIDTH_M,
    HEADING_OFFSETS_DEG,
    ScoopAnchor,
    depth_group,
    level_input,
    measured_food_depth_m,
    scoop_anchor,
)
from policies.segmentation import ClassicalSegmenter, Segmenter

#: bc.model.reference_wait_m: the reference waits for the spoon at most this many policy steps in a row
REFERENCE_WAIT_MAX_STEPS = 5
#: an anchored policy's dish never goes lower over the estimated bowl floor than this: the
#: demonstrations' lowest planned tip is floor + 7-8 mm, and the arm settles a few mm under its
#: target when the layer brakes it there (its 2.5 mm margin then stops every scoop) [m]
FLOOR_CLEARANCE_M = 0.010
#: bc.model.fallback_scoop: before the spoon has been below the rim, a target this far over the lowest
#: tip of the scoop is the network turning back without a scoop [m]
FALLBACK_RISE_M = 0.005
#: bc.model.fallback_stall_steps: a policy step in which the measured tip moved less than this, this far
#: or farther from the last tip target, is a stalled one: the spoon is held short of where it is asked [m]
STILL_STEP_M = 0.001
STALL_LAG_M = 0.005
#: bc.model.fallback_scoop: the fallback is taken only where it ends within this x the policy's max_steps:
#: later it runs into the run's scoop timeout (12 s against the bundled policy's 8.5 s of max_steps)
FALLBACK_END_FACTOR = 1.3
#: the room ahead of a scoop point is measured to this far inside the estimated wall (the bowl's
#: size scaling, ``room_scale``, and training's ``train_room_m``): the dish's half width (20.5 mm)
#: and 3.5 mm [m]
WALL_CLEARANCE_M = 0.024
#: below the rim the tip stays this far inside the estimated wall, and each of the dish's front
#: corners (DISH_HALF_WIDTH_M, the half width and 2 mm, to each side of it) this far: the demos'
#: wall scoops plan the dish 3.5 mm (and its 1 mm point radius) off the wall, and the layer
#: certifies 2.5 mm. With 6 and 5 mm the policy retrained on them scooped 14 of 15 Quickstart
#: scoops, with 4 and 2 mm 15 of 15 (and 10-scoop AFS 14.0 / 16.2 -> 16.8 / 16.6 % on two
#: validation seeds) [m]
TIP_WALL_CLEARANCE_M = 0.004
FRONT_CORNER_CLEARANCE_M = 0.002
#: where the dish's back is no higher than this over the rim (its 10 mm wall and a margin), it stays
#: this far inside the estimated wall: the demonstrations' backs do (at least 9.9 mm in the seen
#: bowl, at any height up to 15 mm over the rim) [m]
BACK_RIM_MARGIN_M = 0.015
BACK_WALL_CLEARANCE_M = 0.010
#: the dish's length from its tip to its back (``imrl_ctrl.sim.robot.DISH_TIP_FROM_BACK_M``) [m]
DISH_LENGTH_M = 0.0445
#: the ``kind`` of a deployable policy checkpoint (checkpoint.json's config)
POLICY_KIND = "imrl-bc-policy"
#: the policy trained by the default config, shipped in the package (reproduced by the README's command)
BUNDLED_POLICY = Path(__file__).resolve().parent / "bundled" / "imrl_sim"


def encode(
    encoder: torch.nn.Module,
    images: NDArray[np.uint8],
    size_px: int,
    batch: int = 64,
    augment: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> torch.Tensor:
    """Encoder features (N, F) of (N, H, W, 3) uint8 RGB images, resized to ``size_px`` (or passed
    through ``augment``, which resizes them: ``policies.data.Augment``); eval mode."""
    out = []
    with torch.inference_mode():
        for i in range(0, len(images), batch):
            x = to_float(images[i : i + batch])
            out.append(encoder(augment(x) if augment is not None else resize(x, size_px)))
    return torch.cat(out) if out else torch.zeros(0)


def scoop_xy(env_rgb: NDArray[np.uint8], segmenter: Segmenter) -> tuple[float, float] | None:
    """The scoop point (x*, y*) in normalised image coordinates of an environment frame (H, W, 3)
    uint8, from ``segmenter``'s target-food mask; None when no food is found."""
    try:
        sp = scoop_point(segmenter.segment(env_rgb), r=SCOOP_POINT_R_PX, m=SCOOP_POINT_M_PX)
    except EmptyMaskError:
        return None
    return sp.x, sp.y


def build_policy_model(doc: dict[str, Any]) -> tuple[PolicyModel, RepresentationTrainConfig, BCTrainConfig]:
    """The architecture of a policy checkpoint's document (no weights loaded)."""
    from policies.train import build_model  # here: policies.train pulls in scikit-learn, which act() never needs

    cfg = doc.get("config", {})
    if cfg.get("kind") != POLICY_KIND:
        raise CheckpointError(
            f"this checkpoint is a {cfg.get('kind', 'representation')!r} checkpoint, not a policy ({POLICY_KIND!r}); "
            "pass the policy folder imrl-train writes (OUT/bc/policy), not OUT/representation/checkpoints/last"
        )
    rep_cfg = RepresentationTrainConfig.model_validate(cfg["representation"])
    bc_cfg = BCTrainConfig.model_validate(cfg["bc"])
    rep: RepresentationModel = build_model(rep_cfg, len(cfg["foods"]), architecture_only=True)
    return policy_model_from(rep, bc_cfg.model, rep_cfg.encoder.input_size_px), rep_cfg, bc_cfg


def load_policy_model(folder: str | Path) -> tuple[PolicyModel, dict[str, Any]]:
    """A deployable policy (eval mode, float32) and its checkpoint document."""
    doc = read_checkpoint(folder)
    model, _, _ = build_policy_model(doc)
    load_model_state(folder, model, cast=True)
    model.eval()
    return model, doc


#: the room scale's bounds (``bc.model.room_scale``): never larger than demonstrated, at least half
ROOM_SCALE_MIN = 0.5


def room_scale(room_m: float | None, train_room_m: float) -> float:
    """The horizontal scale of a scoop whose anchor has ``room_m`` ahead (None: unknown, 1), the
    demos' median being ``train_room_m``."""
    if room_m is None or train_room_m <= 0.0:
        return 1.0
    return float(np.clip(room_m / train_room_m, ROOM_SCALE_MIN, 1.0))


def default_anchor(cfg: dict[str, Any], anchor_z: str, default_xy: tuple[float, float]) -> ScoopAnchor:
    """No food seen: the anchor at the demos' mean reference and level (a checkpoint config's
    ``default_anchor_m``, ``default_level_m``), the preferred heading. A checkpoint of a
    surface-anchored policy from before ``default_level_m`` stored its level as ``default_rim_gap_m``."""
    ref = np.asarray(cfg.get("default_anchor_m", [0.0, 0.0, 0.0]), dtype=np.float64)
    level = float(cfg.get("default_level_m", cfg.get("default_rim_gap_m", 0.0)))
    heading = float(np.arctan2(ref[1], ref[0]) + np.deg2rad(HEADING_OFFSETS_DEG[0]))
    if anchor_z == "floor":  # the reference is the floor under the point, the level the food's height
        return ScoopAnchor(point_m=ref + np.array([0.0, 0.0, level]), rim_gap_m=0.0, xy=default_xy,
                           floor_z_m=float(ref[2]), heading_rad=heading)
    return ScoopAnchor(point_m=ref, rim_gap_m=level, xy=default_xy, heading_rad=heading)


def radius_scale(anchor: ScoopAnchor, train_radius_m: float) -> NDArray[np.float64]:
    """Per tip dimension, how a scoop demonstrated in a bowl of ``train_radius_m`` is scaled in the
    anchor's bowl: horizontally by the radius over the demos' where it is smaller (a scoop sized for
    the demos' bowl would reach a small bowl's walls), never larger; heights and angles as demonstrated."""
    s = 1.0
    if anchor.radius_m > 0.0 and train_radius_m > 0.0:
        s = min(1.0, anchor.radius_m / train_radius_m)
    return np.array([s, s, 1.0, 1.0, 1.0])


def floor_clearance(food_depth: float, submersion_m: float | None, lowest_m: float) -> float:
    """The floor bound of a scoop whose food lies ``food_depth`` over the estimated floor at its anchor
    (NaN: no food found) [m]: ``FLOOR_CLEARANCE_M``, or with ``submersion_m``
    (``bc.model.thin_food_submersion_m``) where the food is thinner than that bound plus it, low enough
    for the dish to go ``submersion_m`` under the surface, never under ``lowest_m``
    (``bc.model.thin_food_floor_m``)."""
    if submersion_m is None or not np.isfinite(food_depth):
        return FLOOR_CLEARANCE_M
    return float(np.clip(food_depth - submersion_m, min(lowest_m, FLOOR_CLEARANCE_M), FLOOR_CLEARANCE_M))


def bound_to_bowl(
    tip_target: NDArray[np.float64],
    anchor: ScoopAnchor,
    corner_clearance_m: float | None = None,
    floor_clearance_m: float = FLOOR_CLEARANCE_M,
) -> NDArray[np.float64]:
    """The tip target (x, y, z, pitch, yaw) kept inside the bowl as perceived (in place, and
    returned): the dish's lowest point (its back, when tipped up) ``floor_clearance_m`` over the
    estimated floor (``floor_clearance``), and the dish inside the estimated wall (``keep_inside_wall``)."""
    low = min(0.0, DISH_LENGTH_M * float(np.sin(tip_target[3])))
    tip_target[2] = max(tip_target[2], anchor.floor_z_m + floor_clearance_m - low)
    keep_inside_wall(tip_target, anchor, corner_clearance_m)
    return tip_target


def keep_inside_wall(
    tip_target: NDArray[np.float64], anchor: ScoopAnchor, corner_clearance_m: float | None = None
) -> None:
    """Keep the dish inside the estimated wall (in place): where the dish's back is no higher than
    ``BACK_RIM_MARGIN_M`` over the rim, the whole dish moves toward the bowl's centre until its back
    is ``BACK_WALL_CLEARANCE_M`` inside the wall and, with ``corner_clearance_m``
    (``bc.model.back_corner_clearance_m``), each of its back's corners (``DISH_HALF_WIDTH_M`` to
    each side) that far (the expert's entry moves forward until the spoon clears, the demos' backs
    stay 10 mm inside); then, below the rim, the tip keeps ``TIP_WALL_CLEARANCE_M`` from the wall
    and each front corner of the dish ``FRONT_CORNER_CLEARANCE_M`` (a wall scoop heads into it)."""
    if anchor.centre_m is None or anchor.radius_m <= WALL_CLEARANCE_M:
        return
    rim_z = anchor.rim_z_m
    pitch, yaw = float(tip_target[3]), float(tip_target[4])
    if tip_target[2] + DISH_LENGTH_M * np.sin(pitch) < rim_z + BACK_RIM_MARGIN_M:
        along = np.array([np.cos(yaw), np.sin(yaw)])
        side = DISH_HALF_WIDTH_M * np.array([-along[1], along[0]])
        points = [(np.zeros(2), BACK_WALL_CLEARANCE_M)]
        if corner_clearance_m is not None:
            points += [(side, corner_clearance_m), (-side, corner_clearance_m)]
        _pull_inside(tip_target, anchor, -DISH_LENGTH_M * np.cos(pitch) * along, points)
    if tip_target[2] < rim_z:  # the tip and the dish's front corners inside the wall
        along = np.array([np.cos(yaw), np.sin(yaw)])
        side = DISH_HALF_WIDTH_M * np.array([-along[1], along[0]])
        corner = FRONT_CORNER_CLEARANCE_M
        front = [(np.zeros(2), TIP_WALL_CLEARANCE_M), (side, corner), (-side, corner)]
        _pull_inside(tip_target, anchor, np.zeros(2), front)


def _pull_inside(
    tip_target: NDArray[np.float64],
    anchor: ScoopAnchor,
    behind: NDArray[np.float64],
    points: list[tuple[NDArray[np.float64], float]],
) -> None:
    """Move the tip target's xy toward the bowl's centre until each point (the tip + ``behind`` +
    its offset) is its clearance inside the estimated wall, one point after the other (in place)."""
    assert anchor.centre_m is not None
    for dxy, clearance in points:
        off = tip_target[:2] + behind + dxy - anchor.centre_m
        d, room = float(np.linalg.norm(off)), anchor.radius_m - clearance
        if d > room:
            tip_target[:2] += off * (room / d - 1.0)


def measure_anchor(
    env_rgb: NDArray[np.uint8],
    depth: NDArray[np.float32] | None,
    camera: tuple[Any, Any] | None,
    segmenter: Segmenter,
    fallback: ScoopAnchor,
) -> tuple[ScoopAnchor, bool]:
    """The scoop anchor of an environment frame (``scoop_anchor``; an AnchorError without depth), and
    whether food was found; ``fallback`` where none was."""
    K, T = camera if camera is not None else (None, None)
    found = scoop_anchor(env_rgb, depth, K, T, segmenter)
    return (found, True) if found is not None else (fallback, False)


@dataclass(frozen=True)
class RuntimeAction:
    """One step's output: q_target (6,) [rad] (a joint-target policy) or tip_target (5,) (x, y, z
    [m], pitch, yaw [rad]: an anchored policy; the other is None); progress in [0, 1]; done: the
    scoop is finished."""

    q_target: NDArray[np.float64] | None
    progress: float
    done: bool
    step: int
    tip_target: NDArray[np.float64] | None = None


class BCRuntime:
    """The trained policy, step by step. ``act`` is pure compute (no I/O, no sleep)."""

    name = "imrl-bc"

    def __init__(
        self,
        model: PolicyModel,
        doc: dict[str, Any],
        *,
        sample: bool = False,
        seed: int = 0,
        segmenter: Segmenter | None = None,
    ) -> None:
        self.model = model.eval()
        cfg = doc["config"]
        self.bc_cfg = BCTrainConfig.model_validate(cfg["bc"])
        self.k = self.bc_cfg.model.frames
        self.max_steps = int(cfg["max_steps"])
        self.default_xy = (float(cfg["default_scoop_xy"][0]), float(cfg["default_scoop_xy"][1]))
        self.train_demos: list[str] = list(cfg.get("demos", {}).get("train", []))
        self.anchored = self.bc_cfg.model.action == ANCHORED
        self.train_radius_m = float(cfg.get("train_radius_m", 0.0))
        self.train_room_m = float(cfg.get("train_room_m", 0.0))
        self.heading = self.bc_cfg.model.anchor_heading
        self.anchor_z = self.bc_cfg.model.anchor_z
        self.lowest_input = self.bc_cfg.model.lowest_input
        #: bc.model.reference_scoop: one reference scoop (L_g, 5) per food-depth group, the groups' edges [m]
        self.references: list[NDArray[np.float64]] | None = None
        self.reference_edges: list[float] = []
        if self.bc_cfg.model.reference_scoop:
            tables = ([cfg["reference_scoop_m"]] if "reference_scoop_m" in cfg else cfg.get("reference_scoops_m"))
            self.reference_edges = [float(e) for e in cfg.get("reference_edges_m", [])]
            if not tables or len(tables) != len(self.reference_edges) + 1:
                raise CheckpointError("this policy was trained with bc.model.reference_scoop but its checkpoint "
                                      "holds no reference_scoop_m (or reference_scoops_m with one more table than "
                                      "reference_edges_m): retrain it")
            self.references = [np.asarray(t, dtype=np.float64).reshape(-1, TIP_DIM) for t in tables]
        #: bc.model.fallback_scoop: the demos' median scoop (L, 5) in the anchor's frame, as the mixture's actions
        self.fallback_scoop: NDArray[np.float64] | None = None
        if self.bc_cfg.model.fallback_scoop:
            table = np.asarray(cfg.get("fallback_scoop_m", []), dtype=np.float64)
            if table.ndim != 2 or table.shape[0] < 2 or table.shape[1] != TIP_DIM or not np.isfinite(table).all():
                raise CheckpointError("this policy has bc.model.fallback_scoop but its checkpoint holds no "
                                      "fallback_scoop_m (L >= 2 tip poses of 5 numbers): retrain it, or set "
                                      "bc.model.fallback_scoop: false in its checkpoint.json")
            self.fallback_scoop = table
        self.default_anchor = default_anchor(cfg, self.anchor_z, self.default_xy)
        self.sample = sample
        self.segmenter: Segmenter = segmenter or ClassicalSegmenter()
        self._gen = torch.Generator()
        self.reset(seed=seed)

    def reset(self, *, seed: int | None = None) -> None:
        """A new scoop: forget the history and the scoop point; reseed sampling."""
        self._wrist: deque[torch.Tensor] = deque(maxlen=self.k)
        self._q: deque[NDArray[np.float64]] = deque(maxlen=self.k)
        self._xy: tuple[float, float] | None = None
        self._anchor: ScoopAnchor | None = None
        self._tip: deque[NDArray[np.float64]] = deque(maxlen=self.k)
        self._low = np.inf  # the lowest tip height this scoop, base frame [m]
        self.scoop_point_found: bool | None = None
        self._t0: float | None = None
        self._step = 0
        self.reference: NDArray[np.float64] | None = None  # this scoop's reference (its food-depth group's)
        self.reference_group: int | None = None
        self._ref_i = 0  # the reference's step this policy step follows
        self._last_tip_target: NDArray[np.float64] | None = None
        self.reference_waits = 0  # policy steps the reference waited for the spoon (``reference_wait_m``)
        self._waiting = 0  # ... in a row, now
        self.tracking_lags_m: list[float] = []  # per step: the measured tip's distance from the last tip target
        self.floor_clearance_m = FLOOR_CLEARANCE_M  # this scoop's floor bound (``floor_clearance``) [m]
        self.fallback: str | None = None  # bc.model.fallback_scoop: why this scoop follows it ("hover", "stall")
        self.fallback_join: int | None = None  # ... from which of its steps
        self._fb_i = 0  # the fallback scoop's next step
        self._still = 0  # policy steps in a row the tip stood still below the rim, short of its target
        self._prev_tip: NDArray[np.float64] | None = None
        if seed is not None:
            self._gen.manual_seed(int(seed))

    def _scoop_point(self, env_rgb: NDArray[np.uint8]) -> tuple[float, float]:
        if self._xy is None:
            xy = scoop_xy(env_rgb, self.segmenter)
            self.scoop_point_found = xy is not None
            self._xy = xy if xy is not None else self.default_xy  # no food seen: the demos' mean point
        return self._xy

    @property
    def anchor(self) -> ScoopAnchor | None:
        """This scoop's anchor (None before its first step, or for a joint-target policy)."""
        return self._anchor

    def _scale(self, anchor: ScoopAnchor) -> NDArray[np.float64]:
        """How the demonstrated scoop is scaled in this bowl, per tip dimension; heights and angles
        as demonstrated. With ``bc.model.room_scale``: horizontally by the room ahead of the anchor
        (``room_scale``). Else horizontally by the bowl's radius over the demos' where it is smaller
        (a scoop sized for the demos' bowl would reach a small bowl's walls), never larger."""
        if self.bc_cfg.model.room_scale:  # by the room ahead, as the training scaled each demo
            s = room_scale(anchor.room_ahead_m(WALL_CLEARANCE_M), self.train_room_m)
            return np.array([s, s, 1.0, 1.0, 1.0])
        return radius_scale(anchor, self.train_radius_m)

    def _scoop_anchor(
        self, env_rgb: NDArray[np.uint8], depth: NDArray[np.float32] | None, camera: tuple[Any, Any] | None
    ) -> ScoopAnchor:
        if self._anchor is None:
            self._anchor, self.scoop_point_found = measure_anchor(env_rgb, depth, camera, self.segmenter,
                                                                  self.default_anchor)
            self._xy = self._anchor.xy
            mc = self.bc_cfg.model
            self.floor_clearance_m = floor_clearance(
                measured_food_depth_m(self._anchor, self.scoop_point_found),
                mc.thin_food_submersion_m, mc.thin_food_floor_m)
        return self._anchor

    def act(
        self,
        wrist_rgb: NDArray[np.uint8],
        env_rgb: NDArray[np.uint8],
        q: NDArray[np.float64],
        t: float,
        *,
        env_depth: NDArray[np.float32] | None = None,
        env_camera: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
        tip: NDArray[np.float64] | None = None,
    ) -> RuntimeAction:
        """wrist_rgb, env_rgb: (H, W, 3) uint8 RGB; q: joint positions (6,) [rad]; t: time [s].
        An anchored policy also needs env_depth (H, W) [m], env_camera (K (3, 3), T_base_cam (4, 4))
        and tip, the spoon tip's pose at q (5,) (x, y, z [m], pitch, yaw [rad])."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (6,) or not np.isfinite(q).all():
            raise ValueError(f"q must be 6 finite joint positions [rad], got {q!r}")
        extra = None
        if self.anchored:
            tip_a = np.asarray(tip if tip is not None else [], dtype=np.float64)
            if tip_a.shape != (TIP_DIM,) or not np.isfinite(tip_a).all():
                raise ValueError(f"an anchored policy needs the tip pose (x, y, z, pitch, yaw) at q, got {tip!r}")
            anchor = self._scoop_anchor(env_rgb, env_depth, env_camera)
            point, level = level_input(anchor, self.anchor_z, self.bc_cfg.model.level_rim_over_floor_m,
                                       self.scoop_point_found)
            ref = np.array([*point, 0.0, anchor.heading_rad if self.heading else 0.0])
            scale = self._scale(anchor)
            self._low = min(self._low, float(tip_a[2]))
            if self.fallback is not None:  # the rest of this scoop is the fallback scoop's: no network
                self._step += 1
                return self._fallback_action(anchor, ref, scale)
            self._tip.append(action_from_target(tip_a, ref, ANCHORED) / scale)
            tips = [self._tip[0]] * (self.k - len(self._tip)) + list(self._tip)
            inputs = [*np.concatenate(tips), level]
            if self.lowest_input:
                inputs.append(self._low - float(point[2]))
            ref_step = None  # bc.model.reference_scoop: the reference scoop's pose at this step (its last after)
            if self.references is not None:
                if self.reference is None:  # the group of the depth measured once per scoop (none: the middle)
                    depth = measured_food_depth_m(anchor, self.scoop_point_found)
                    self.reference_group = depth_group(depth, self.reference_edges)
                    self.reference = self.references[self.reference_group]
                ref_step = self.reference[min(self._reference_step(tip_a), len(self.reference) - 1)]
                inputs.extend(ref_step)
            extra = torch.tensor([inputs], dtype=torch.float32)
        xy = self._scoop_point(env_rgb)
        if self._t0 is None:
            self._t0 = t
        m = self.model
        with torch.inference_mode():
            f = m.encoder(resize(to_float(np.stack([wrist_rgb, env_rgb])), m.input_size_px))
            self._wrist.append(f[0])
            self._q.append(q)
            pad = self.k - len(self._wrist)
            wrist = torch.stack([self._wrist[0]] * pad + list(self._wrist))[None]
            q_hist = torch.as_tensor(np.stack([self._q[0]] * pad + list(self._q)), dtype=torch.float32)[None]
            out = m.bc(wrist, f[1:2], torch.tensor([xy], dtype=torch.float32), q_hist,
                       torch.tensor([t - self._t0], dtype=torch.float32), extra)
            a_n = out.mixture.sample(self._gen) if self.sample else out.mixture.mode()
            a = m.bc.action_norm.denormalize(a_n)[0].double().numpy()
            progress = float(torch.sigmoid(out.progress_logit[0]))
        self._step += 1
        mc = self.bc_cfg.model
        if self.reference is not None and mc.reference_timing:  # the reference's steps, not the progress head
            done = self._ref_i >= len(self.reference) - 1 or self._step >= self.max_steps
        else:
            done = progress >= mc.done_progress or self._step >= self.max_steps
        if self.anchored:
            if ref_step is not None:
                a = bound_residual(a, mc.residual_bound_m, mc.residual_bound_rad) + ref_step
            tip_target = self._on_anchor(a, anchor, ref, scale)
            if self.fallback_scoop is not None and self._falls_back(tip_a, tip_target, done, anchor, ref, scale):
                return self._fallback_action(anchor, ref, scale)
            self._last_tip_target = tip_target.copy()
            return RuntimeAction(q_target=None, progress=progress, done=done, step=self._step, tip_target=tip_target)
        target = target_from_action(a, q, self.bc_cfg.model.action)
        return RuntimeAction(q_target=target, progress=progress, done=done, step=self._step)



    def _falls_back(
        self,
        tip: NDArray[np.float64],
        tip_target: NDArray[np.float64],
        done: bool,
        anchor: ScoopAnchor,
        ref: NDArray[np.float64],
        scale: NDArray[np.float64],
    ) -> bool:
        """``bc.model.fallback_scoop``: whether this step hands the scoop to the fallback scoop, and
        from which of its steps (``fallback``, ``fallback_join``). "hover": the spoon has not been
        below the rim yet and the network turns back up or says done; it joins the fallback where
        that passes the spoon's height. "stall" (``fallback_stall_steps``): the spoon stood still below
        the rim that many steps, each time short of the last target by ``STALL_LAG_M`` or more (held
        there: by the safety layer, a bound, the food; a spoon that reached its target and waits is
        the network's choice); it joins at the fallback's pose nearest the spoon after its dive. Either
        only where the fallback ends within ``FALLBACK_END_FACTOR`` x ``max_steps``."""
        assert self.fallback_scoop is not None
        rim = anchor.rim_z_m
        moved = np.inf if self._prev_tip is None else float(np.linalg.norm(tip[:3] - self._prev_tip[:3]))
        lag = 0.0 if self._last_tip_target is None else float(np.linalg.norm(tip[:3] - self._last_tip_target[:3]))
        self._prev_tip = tip.copy()
        stalled = moved < STILL_STEP_M and lag >= STALL_LAG_M and tip[2] < rim
        self._still = self._still + 1 if stalled else 0
        n = self.bc_cfg.model.fallback_stall_steps
        if self._low > rim and (done or tip_target[2] > self._low + FALLBACK_RISE_M):
            why = "hover"
        elif n is not None and self._still >= n:
            why = "stall"
        else:
            return False
        poses = target_from_action(self.fallback_scoop * scale, ref, ANCHORED)  # only once a trigger fired
        z = poses[:, 2]
        if why == "hover":
            below = np.flatnonzero(z <= tip[2])
            join = int(below[0]) if below.size else 0
        else:
            dive = int(np.flatnonzero(z <= z.min() + FALLBACK_RISE_M)[0])
            join = dive + int(np.argmin(np.linalg.norm(poses[dive:, :3] - tip[:3], axis=1)))
        if self._step + len(poses) - join > FALLBACK_END_FACTOR * self.max_steps:
            return False  # too late: it would not end before the scoop's timeout
        self.fallback, self.fallback_join, self._fb_i = why, join, join
        return True

    def _on_anchor(
        self, a: NDArray[np.float64], anchor: ScoopAnchor, ref: NDArray[np.float64], scale: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """An action (the mixture's, or a fallback pose) as a tip target on this scoop's anchor, kept
        inside the bowl as perceived (``bound_to_bowl``)."""
        return bound_to_bowl(target_from_action(a * scale, ref, ANCHORED), anchor,
                             self.bc_cfg.model.back_corner_clearance_m, self.floor_clearance_m)

    def _fallback_action(
        self, anchor: ScoopAnchor, ref: NDArray[np.float64], scale: NDArray[np.float64]
    ) -> RuntimeAction:
        """The fallback scoop's next pose on this scoop's anchor, bounded as the network's are; done
        after its last."""
        assert self.fallback_scoop is not None
        n = len(self.fallback_scoop)
        tip_target = self._on_anchor(self.fallback_scoop[min(self._fb_i, n - 1)], anchor, ref, scale)
        self._fb_i += 1
        self._last_tip_target = tip_target.copy()
        return RuntimeAction(q_target=None, progress=min(1.0, self._fb_i / n), done=self._fb_i >= n,
                             step=self._step, tip_target=tip_target)

    def _reference_step(self, tip: NDArray[np.float64]) -> int:
        """The reference's step for this policy step: the next one, unless ``reference_wait_m`` is set
        and the measured tip is farther than it from the last tip target (then the same one again, for
        at most ``REFERENCE_WAIT_MAX_STEPS`` steps in a row: a target the safety layer keeps refusing
        is not reached by asking again)."""
        if self._last_tip_target is None:
            return self._ref_i
        lag = float(np.linalg.norm(tip[:3] - self._last_tip_target[:3]))
        self.tracking_lags_m.append(lag)
        wait = self.bc_cfg.model.reference_wait_m
        if wait is not None and lag > wait and self._waiting < REFERENCE_WAIT_MAX_STEPS:
            self.reference_waits += 1
            self._waiting += 1
        else:
            self._ref_i += 1
            self._waiting = 0
        return self._ref_i


def bound_residual(
    offset: NDArray[np.float64], bound_m: float | None, bound_rad: float | None
) -> NDArray[np.float64]:
    """An offset (x, y, z [m], pitch, yaw [rad]) from the reference scoop clipped to +-bound_m in each
    position and +-bound_rad in each angle (``bc.model.residual_bound_m/_rad``; None: unbounded)."""
    out = np.array(offset, dtype=np.float64)
    if bound_m is not None:
        out[:3] = np.clip(out[:3], -bound_m, bound_m)
    if bound_rad is not None:
        out[3:] = np.clip(out[3:], -bound_rad, bound_rad)
    return out


def load_runtime(folder: str | Path = BUNDLED_POLICY, *, sample: bool = False, seed: int = 0) -> BCRuntime:
    """A ``BCRuntime`` from a policy checkpoint folder (default: the bundled policy)."""
    p = Path(folder)
    if p == BUNDLED_POLICY and not (p / "checkpoint.json").is_file():
        raise CheckpointError(
            f"the bundled policy is missing from {p}: reinstall the package, or train one (README: Training)"
        )
    model, doc = load_policy_model(p)
    return BCRuntime(model, doc, sample=sample, seed=seed)


def act_latency(runtime: BCRuntime, steps: list[dict[str, Any]], repeats: int) -> dict[str, float]:
    """Wall time of ``act`` [ms] over ``repeats`` scoops of ``steps`` (each the keyword arguments of
    one ``act`` but the time): p50/p90/p99 of the steps after a scoop's first, and the first steps'
    median (it also segments the env frame, and an anchored policy measures its anchor)."""
    times: list[float] = []
    firsts: list[float] = []
    for _ in range(repeats):
        runtime.reset()
        for i, kw in enumerate(steps):
            t0 = time.perf_counter()
            runtime.act(t=0.1 * i, **kw)
            (firsts if i == 0 else times).append((time.perf_counter() - t0) * 1e3)
    a = np.array(times)
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p90_ms": float(np.percentile(a, 90)),
        "p99_ms": float(np.percentile(a, 99)),
        "first_step_p50_ms": float(np.median(firsts)),
        "steps": len(times),
    }
