"""Behaviour cloning on IMRL's representation (``imrl-train --stage bc``, and the second stage of
``imrl-train CONFIG``).

Data: the recorded demonstrations (``policies.demos``), one sample per policy step: the last k
eye-in-hand frames and joint positions (the first step repeated before a demo's start, as the
runtime pads), the environment frame, the scoop point and the time since the demo's first step;
the target is the demonstrated next joint target, and the step's progress ``i / (T - 1)``.

The image trunk is run once over every frame (its features are cached); the z heads on top of it
(z_vp, z_u, l) and the BC network learn from ``NLL + progress_weight * BCE(progress)``. Joint
inputs get Gaussian noise (``q_noise_rad``) while the target stays the demonstrated joint target,
so the network sees states a little off the demonstrations and learns to return to them.

The scoop point is computed as the runtime computes it, by segmenting the first environment frame
of each demo (``policies.runtime.scoop_xy``), so training and deployment see the same input; so is
the anchored action's scoop anchor (``policies.scene_anchor``, from that frame's depth and the
camera's calibration). For ``action: anchored`` the target is the demonstrated tip pose at the next
joint target relative to the anchor, and the inputs add the last k tip poses relative to it (with
``tip_noise_m`` / ``q_noise_rad`` noise) and the rim's height above it.
The deployable checkpoint (``OUT/policy``) stores its weights at ``storage`` precision; the model is
rounded to that precision before the final evaluation, so what is evaluated is what is shipped.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch.nn import functional as F  # noqa: N812

from policies.bc import (
    ANCHORED,
    TIP_DIM,
    ActionNorm,
    PolicyModel,
    action_from_target,
    nll,
    policy_model_from,
)
from policies.checkpoint import CheckpointError, save_checkpoint
from policies.config import BCTrainConfig, RepresentationTrainConfig
from policies.data import Augment, DataError
from policies.demos import DemoFile, DemoFormatError
from policies.primitive import median_scoop
from policies.representation import RepresentationModel
from policies.runtime import POLICY_KIND, WALL_CLEARANCE_M, encode, room_scale, scoop_xy
from policies.scene_anchor import depth_group, food_depth_m, level_input, scoop_anchor
from policies.segmentation import ClassicalSegmenter, Segmenter
from policies.train import write_csv


@dataclass
class BCData:
    """Every step of a set of demos, concatenated (N steps in all, k frames of history).

    wrist_f, env_f: (N, F) encoder features; q, actions: (N, 6) [rad]; tip, tip_targets: (N, 5) the
    tip at q and at the action (x, y, z [m], pitch, yaw [rad]); anchor: (N, 5) the demo's scoop
    anchor's reference (x, y, z [m], 0, yaw or 0; ``ScoopAnchor.reference``), NaN where none was found;
    level: (N,) [m] its level input (the rim over the scoop point, or the food over the floor); t_rel:
    (N,) [s] since the demo's first step; xy: (N, 2) the demo's scoop point; progress: (N,) in
    [0, 1]; hist: (N, k) indices of each step's history, oldest first; demos: names; lengths:
    steps per demo."""

    wrist_f: torch.Tensor
    env_f: torch.Tensor
    q: torch.Tensor
    actions: torch.Tensor
    tip: torch.Tensor
    tip_targets: torch.Tensor
    anchor: torch.Tensor
    level: torch.Tensor
    t_rel: torch.Tensor
    xy: torch.Tensor
    progress: torch.Tensor
    hist: torch.Tensor
    demos: list[str]
    lengths: list[int]
    scoop_point_found: list[bool]
    radius: list[float]
    #: (C + 1, N, F) each step's wrist and env features: [0] the clean frames (wrist_f and env_f are
    #: views of it), [1:] the augmented copies (``bc.data.augment_copies``); None without copies
    wrist_views: torch.Tensor | None = None
    env_views: torch.Tensor | None = None
    #: (N,) the lowest the measured tip has been in its demo up to each step, base frame z [m]
    low: torch.Tensor | None = None
    #: per demo: the room ahead of its anchor along the heading, to the wall clearance [m] (NaN: none)
    room: list[float] | None = None
    #: (N,) each step's horizontal scale (``bc.model.room_scale``): offsets are divided by it; None: 1
    hscale: torch.Tensor | None = None
    #: per demo: the food's height over the estimated floor at its anchor [m] (NaN: none found)
    depth: list[float] | None = None
    #: the reference scoops (``bc.model.reference_scoop``), each (L_g, 5): the training demos' median
    #: scoop in the anchor's frame, one pose per step, one per food-depth group (``reference_bins``);
    #: None without the option
    reference: list[torch.Tensor] | None = None
    #: the food-depth groups' ascending edges [m] (``reference_bins`` - 1 of them)
    reference_edges: list[float] = field(default_factory=list)

    def reference_group(self) -> list[int]:
        """Each demo's food-depth group (``depth_group`` of its depth)."""
        depth = self.depth if self.depth is not None else [float("nan")] * len(self.lengths)
        return [depth_group(d, self.reference_edges) for d in depth]

    def reference_at(self, idx: torch.Tensor) -> torch.Tensor:
        """The reference scoop's pose (B, 5) of each step's demo's group at the step's index in its
        demo (its last pose after)."""
        if self.reference is None:
            raise ValueError("bc.model.reference_scoop needs the reference scoop (BCData.reference)")
        step = torch.cat([torch.arange(n) for n in self.lengths])[idx]
        group = torch.cat([torch.full((n,), g) for n, g in zip(self.lengths, self.reference_group(), strict=True)])
        group = group[idx]
        out = torch.empty((len(idx), TIP_DIM), dtype=self.reference[0].dtype)
        for g, ref in enumerate(self.reference):
            m = group == g
            out[m] = ref[step[m].clamp(max=ref.shape[0] - 1)]
        return out

    def __len__(self) -> int:
        return int(self.q.shape[0])


def demo_names(f: DemoFile, filter_key: str, success_only: bool) -> list[str]:
    try:
        names = f.demos(filter_key)
        if success_only:
            ok = set(f.demos("success"))
            names = [n for n in names if n in ok]
    except KeyError as err:
        raise DataError(str(err.args[0])) from None
    return names


def load_bc_data(
    path: str | Path,
    names: list[str],
    encoder: torch.nn.Module,
    size_px: int,
    k: int,
    segmenter: Segmenter,
    progress: bool = True,
    heading: bool = False,
    augment: Augment | None = None,
    copies: int = 0,
    anchor_z: str = "surface",
    rim_over_floor: float | None = None,
) -> BCData:
    """Read and encode the demos ``names`` of the file at ``path``. ``heading``: each anchor carries
    its scoop heading as its yaw (``bc.model.anchor_heading``), else a yaw of 0. ``anchor_z``: the
    anchor's reference height and level input (``bc.model.anchor_z``; ``rim_over_floor``:
    ``bc.model.level_rim_over_floor_m``, see ``level_input``). ``copies`` > 0:
    the trunk also encodes that many draws of ``augment`` of every frame (``BCData.wrist_views``)."""
    from tqdm import tqdm

    keys = ("wrist_f", "env_f", "q", "actions", "tip", "tip_targets", "anchor", "level", "t_rel", "xy", "progress",
            "low")
    parts: dict[str, list[Any]] = {key: [] for key in keys}
    n_aug = copies if augment is not None else 0
    views: dict[str, list[list[torch.Tensor]]] = {side: [[] for _ in range(n_aug)] for side in ("wrist", "env")}
    hist: list[NDArray[np.int64]] = []
    lengths: list[int] = []
    found: list[bool] = []
    radius: list[float] = []
    room: list[float] = []
    depth: list[float] = []
    offset = 0
    if not names:
        raise DataError(f"{path}: no demos to train on (check data.train_filter / success_only)")
    with DemoFile(path) as f:
        for name in tqdm(names, desc="encoding demos", unit="demo", disable=not progress, dynamic_ncols=True):
            d = f.demo(name, obs_keys=["eye_in_hand_rgb", "env_rgb", "env_depth", "joint_pos", "tip_pose", "t"])
            n = d.num_samples
            if n < 2:
                raise DataError(f"{path}: {name} has {n} step(s); a demo needs at least 2")
            xy = scoop_xy(d.obs["env_rgb"][0], segmenter)
            found.append(xy is not None)
            K = np.asarray(d.attrs["env_camera_intrinsics"], dtype=np.float64).reshape(3, 3)
            T_cam = np.asarray(d.attrs["env_camera_pose"], dtype=np.float64).reshape(4, 4)
            anchor = scoop_anchor(d.obs["env_rgb"][0], d.obs["env_depth"][0].astype(np.float32), K, T_cam, segmenter)
            yaw = anchor.heading_rad if anchor is not None and heading else 0.0
            ref, level = level_input(anchor, anchor_z, rim_over_floor) if anchor is not None else (None, np.nan)
            a5 = [*ref, 0.0, yaw] if ref is not None else [np.nan] * TIP_DIM
            radius.append(anchor.radius_m if anchor is not None and anchor.radius_m > 0 else np.nan)
            ahead = anchor.room_ahead_m(WALL_CLEARANCE_M) if anchor is not None else None
            room.append(ahead if ahead is not None else np.nan)
            depth.append(food_depth_m(anchor) if anchor is not None else np.nan)
            parts["anchor"].append(torch.tensor([a5] * n, dtype=torch.float32))
            parts["level"].append(torch.full((n,), level))
            parts["tip"].append(torch.as_tensor(d.obs["tip_pose"], dtype=torch.float32))
            parts["low"].append(torch.cummin(parts["tip"][-1][:, 2], dim=0).values)
            parts["tip_targets"].append(torch.as_tensor(d.tip_targets, dtype=torch.float32))
            parts["wrist_f"].append(encode(encoder, d.obs["eye_in_hand_rgb"], size_px))
            parts["env_f"].append(encode(encoder, d.obs["env_rgb"], size_px))
            for c in range(n_aug):
                views["wrist"][c].append(encode(encoder, d.obs["eye_in_hand_rgb"], size_px, augment=augment))
                views["env"][c].append(encode(encoder, d.obs["env_rgb"], size_px, augment=augment))
            parts["q"].append(torch.as_tensor(d.obs["joint_pos"], dtype=torch.float32))
            parts["actions"].append(torch.as_tensor(d.actions, dtype=torch.float32))
            t = np.asarray(d.obs["t"], dtype=np.float64)
            parts["t_rel"].append(torch.as_tensor(t - t[0], dtype=torch.float32))
            parts["xy"].append(torch.tensor([xy if xy is not None else (np.nan, np.nan)] * n, dtype=torch.float32))
            parts["progress"].append(torch.arange(n, dtype=torch.float32) / (n - 1))
            i = np.arange(n)[:, None] + np.arange(-k + 1, 1)[None, :]
            hist.append(offset + np.clip(i, 0, None))
            lengths.append(n)
            offset += n
    cat: dict[str, Any] = {key: torch.cat(v) for key, v in parts.items()}
    if torch.isnan(cat["xy"]).all():
        raise DataError(f"{path}: the segmenter found no food in any demo's first environment frame")
    stacked: dict[str, torch.Tensor] = {}
    if n_aug:
        for side in ("wrist", "env"):
            stacked[side] = torch.stack([cat[f"{side}_f"]] + [torch.cat(v) for v in views[side]])
            cat[f"{side}_f"] = stacked[side][0]
    return BCData(**cat, hist=torch.as_tensor(np.concatenate(hist)), demos=list(names), lengths=lengths,
                  scoop_point_found=found, radius=radius, room=room, depth=depth,
                  wrist_views=stacked.get("wrist"), env_views=stacked.get("env"))


@dataclass(frozen=True)
class SceneDefaults:
    """What stands in for a scoop point or anchor the segmenter did not find: the training demos'
    means. xy (2,) normalised image coordinates; anchor (5,) (x, y, z [m], 0, heading [rad] or 0);
    level [m]."""

    xy: torch.Tensor
    anchor: torch.Tensor
    level: float
    radius: float = 0.0

    @staticmethod
    def of(data: BCData) -> SceneDefaults:
        return SceneDefaults(torch.nanmean(data.xy, dim=0), torch.nan_to_num(torch.nanmean(data.anchor, dim=0)),
                             float(torch.nan_to_num(torch.nanmean(data.level))),
                             float(np.nanmean(data.radius)) if len(data.radius) else 0.0)

    def fill(self, data: BCData) -> None:
        data.xy[torch.isnan(data.xy).any(-1)] = self.xy
        data.anchor[torch.isnan(data.anchor).any(-1)] = self.anchor
        data.level[torch.isnan(data.level)] = self.level


def _targets(cfg: BCTrainConfig, data: BCData, idx: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """The demonstrated next targets of steps ``idx`` as the mixture models them (unnormalised)."""
    if cfg.model.action == ANCHORED:
        rel = _unscaled(action_from_target(data.tip_targets[idx], ref, ANCHORED), data, idx)
        return rel - data.reference_at(idx) if cfg.model.reference_scoop else rel
    return action_from_target(data.actions[idx], ref, cfg.model.action)


def _unscaled(rel: torch.Tensor, data: BCData, idx: torch.Tensor) -> torch.Tensor:
    """Tip offsets (B, ..., 5) relative to the anchor with their horizontal part divided by each
    step's scale (``BCData.hscale``): the demonstrated scoop as it would be with the median room."""
    if data.hscale is None:
        return rel
    s = data.hscale[idx].reshape(-1, *([1] * (rel.ndim - 1)))
    return torch.cat([rel[..., :2] / s, rel[..., 2:]], dim=-1)


def _extra(cfg: BCTrainConfig, data: BCData, idx: torch.Tensor, tip_noise: torch.Tensor | None) -> torch.Tensor | None:
    """The anchored network's extra inputs: the last k tip poses relative to the anchor, its level
    and (``bc.model.lowest_input``) the lowest tip height so far relative to the anchor."""
    if cfg.model.action != ANCHORED:
        return None
    rel = _unscaled(action_from_target(data.tip[data.hist[idx]], data.anchor[idx][:, None, :], ANCHORED), data, idx)
    if tip_noise is not None:
        rel = rel + tip_noise
    parts = [rel.reshape(len(idx), -1), data.level[idx][:, None]]
    if cfg.model.lowest_input:
        if data.low is None:
            raise ValueError("bc.model.lowest_input needs each step's lowest tip so far (BCData.low)")
        low = data.low[idx] - data.anchor[idx][:, 2]
        if tip_noise is not None:  # the newest tip's height noise: the lowest is never above it
            low = torch.minimum(low + tip_noise[:, -1, 2], rel[:, -1, 2])
        parts.append(low[:, None])
    if cfg.model.reference_scoop:
        parts.append(data.reference_at(idx))
    return torch.cat(parts, dim=-1)


def _demo_scoops(data: BCData) -> list[NDArray[np.float64]]:
    """Each demo's tip targets relative to its anchor (divided by its horizontal scale, as the
    mixture sees them), (n_i, 5) each."""
    rel = _unscaled(action_from_target(data.tip_targets, data.anchor, ANCHORED), data, torch.arange(len(data)))
    return [r.double().numpy() for r in torch.split(rel, data.lengths)]


def reference_scoop(data: BCData) -> torch.Tensor:
    """The reference scoop (L, 5) of ``data``'s demos: their median scoop in the anchor's frame."""
    return torch.as_tensor(median_scoop(_demo_scoops(data)), dtype=torch.float32)


def reference_scoops(data: BCData, groups: int) -> tuple[list[torch.Tensor], list[float]]:
    """``bc.model.reference_bins``: ``data``'s demos split into ``groups`` of equal count by their
    food depth (``BCData.depth``), each group's median scoop, and the groups' edges [m]. A demo
    without a depth counts in the middle group (as a scoop whose camera found no food)."""
    if groups == 1:
        return [reference_scoop(data)], []
    rows = _demo_scoops(data)
    depth = np.asarray(data.depth if data.depth is not None else [np.nan] * len(rows), dtype=np.float64)
    known = depth[np.isfinite(depth)]
    if known.size < groups:
        raise DataError(f"bc.model.reference_bins: {groups} food-depth groups need at least {groups} training demos "
                        f"whose anchor was measured, found {known.size}: lower reference_bins")
    edges = [float(v) for v in np.quantile(known, np.arange(1, groups) / groups)]
    member = [depth_group(d, edges) for d in depth]
    refs = []
    for g in range(groups):
        mine = [r for r, m in zip(rows, member, strict=True) if m == g]
        if not mine:
            raise DataError(f"bc.model.reference_bins: food-depth group {g + 1} of {groups} holds no training demo "
                            f"(edges {[round(e, 4) for e in edges]} m; many demos share a depth): lower reference_bins")
        refs.append(torch.as_tensor(median_scoop(mine), dtype=torch.float32))
    return refs, edges


def _demo_scales(data: BCData, train_room: float) -> torch.Tensor:
    """Each step's horizontal scale: its demo's room over the median room (``room_scale``)."""
    per_demo = [room_scale(None if np.isnan(r) else r, train_room) for r in (data.room or [])]
    return torch.cat([torch.full((n,), s, dtype=torch.float32) for s, n in zip(per_demo, data.lengths, strict=True)])


def _features(
    data: BCData, idx: torch.Tensor, h: torch.Tensor, gen: torch.Generator | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """The wrist features (B, k, F) of histories ``h`` and the env features (B, F) of steps ``idx``:
    the clean frames, or with ``gen`` (training) and augmented copies, each frame drawn at random
    from its clean and augmented versions."""
    if gen is None or data.wrist_views is None or data.env_views is None:
        return data.wrist_f[h], data.env_f[idx]
    n = data.wrist_views.shape[0]
    wrist = data.wrist_views[torch.randint(0, n, h.shape, generator=gen), h]
    env = data.env_views[torch.randint(0, n, idx.shape, generator=gen), idx]
    return wrist, env


def _forward(
    model: PolicyModel,
    cfg: BCTrainConfig,
    data: BCData,
    idx: torch.Tensor,
    q_noise: torch.Tensor | None = None,
    tip_noise: torch.Tensor | None = None,
    gen: torch.Generator | None = None,
) -> Any:
    """The network on steps ``idx``, and each step's reference for its action (the joint positions,
    or the anchor). ``gen`` (training): draw each frame from its augmented copies too."""
    h = data.hist[idx]
    q_hist = data.q[h]
    if q_noise is not None:
        q_hist = q_hist + q_noise
    wrist, env = _features(data, idx, h, gen)
    out = model.bc(wrist, env, data.xy[idx], q_hist, data.t_rel[idx], _extra(cfg, data, idx, tip_noise))
    return out, data.anchor[idx] if cfg.model.action == ANCHORED else q_hist[:, -1]


def evaluate_bc(model: PolicyModel, cfg: BCTrainConfig, data: BCData) -> dict[str, float]:
    """On every step of ``data``: NLL, the deterministic action's error (joint targets [rad]: mean
    abs, and the mean over steps of the worst joint; tip poses: position [mm] and angles [rad]),
    progress MAE, and how often done would be said too early."""
    model.eval()
    with torch.inference_mode():
        idx = torch.arange(len(data))
        out, ref = _forward(model, cfg, data, idx)
        tgt = _targets(cfg, data, idx, ref)
        pred = model.bc.action_norm.denormalize(out.mixture.mode())
        err = (pred - tgt).abs()
        prog = torch.sigmoid(out.progress_logit)
        early = (prog >= cfg.model.done_progress) & (data.progress < 0.9)
        if cfg.model.action == ANCHORED:
            errs = {"tip_mae_mm": float(err[:, :3].mean() * 1e3), "action_mae_rad": float(err[:, 3:].mean()),
                    "action_max_joint_rad": float(err[:, 3:].max(-1).values.mean())}
        else:
            errs = {"action_mae_rad": float(err.mean()), "action_max_joint_rad": float(err.max(-1).values.mean())}
        return {
            "nll": float(nll(out.mixture, model.bc.action_norm.normalize(tgt))),
            **errs,
            "progress_mae": float((prog - data.progress).abs().mean()),
            "early_done_fraction": float(early.float().mean()),
        }


@dataclass
class BCResult:
    out: Path
    policy_dir: Path
    history: list[dict[str, Any]]
    seconds: float
    model: PolicyModel


def _normalise(model: PolicyModel, cfg: BCTrainConfig, train: BCData) -> None:
    bc = model.bc
    norm_q = ActionNorm.fit(train.q)
    bc.q_mean.copy_(norm_q.mean)
    bc.q_std.copy_(norm_q.std)
    idx = torch.arange(len(train))
    ref = train.anchor if cfg.model.action == ANCHORED else train.q  # each step's own, unnoised
    norm_a = ActionNorm.fit(_targets(cfg, train, idx, ref))
    bc.act_mean.copy_(norm_a.mean)
    bc.act_std.copy_(norm_a.std)
    extra = _extra(cfg, train, idx, None)
    if extra is not None:
        norm_x = ActionNorm.fit(extra)
        bc.x_mean.copy_(norm_x.mean)
        bc.x_std.copy_(norm_x.std)
    bc.t_scale.fill_(max(float(train.t_rel.max()), 1e-3))  # the longest demo's duration [s]


def _optimizer(model: PolicyModel, cfg: BCTrainConfig) -> torch.optim.Optimizer:
    o = cfg.optim
    bc = model.bc
    own = [p for n, p in bc.named_parameters() if not n.startswith("heads.")]
    groups: list[dict[str, Any]] = [{"params": own, "lr": o.lr}]
    heads = list(bc.heads.parameters())
    if o.fine_tune == "z_heads":
        groups.append({"params": heads, "lr": o.lr * o.z_lr_scale})
    else:
        for p in heads:
            p.requires_grad_(False)
    for p in model.encoder.parameters():  # the trunk's features are cached: it cannot learn here
        p.requires_grad_(False)
    return torch.optim.AdamW(groups, weight_decay=o.weight_decay)


def round_to_storage(model: PolicyModel, storage: str) -> None:
    """Round the model's saved floating tensors to ``storage`` precision in place (what the checkpoint
    holds; non-persistent buffers such as the encoder's input normalisation are not saved, so not rounded)."""
    if storage == "fp16":
        with torch.no_grad():
            for t in model.state_dict(keep_vars=True).values():
                if t.is_floating_point():
                    t.copy_(t.half().float())


def save_policy(
    folder: Path,
    model: PolicyModel,
    rep_cfg: RepresentationTrainConfig,
    cfg: BCTrainConfig,
    foods: list[str],
    max_steps: int,
    default_xy: list[float],
    demos: dict[str, Any],
    meta: dict[str, Any],
    *,
    default_anchor_m: list[float] | None = None,
    default_level_m: float = 0.0,
    train_radius_m: float = 0.0,
    train_room_m: float = 0.0,
    reference_scoop_m: list[list[list[float]]] | None = None,
    reference_edges_m: list[float] | None = None,
    fallback_scoop_m: list[list[float]] | None = None,
) -> dict[str, Any]:
    """Write a deployable policy folder (``policies.runtime.load_runtime`` reads it); returns its config.
    ``default_xy``, ``default_anchor_m`` (3,, the anchor's reference) and ``default_level_m``: what the
    runtime uses where its segmenter finds no food (the training demos' means); ``train_radius_m``: the demos' bowl
    radius as the camera measured it (an anchored policy scales its scoop down to a smaller bowl);
    ``train_room_m``: the demos' median room ahead of the anchor (``bc.model.room_scale``);
    ``reference_scoop_m``: the reference scoops, one (L_g, 5) per food-depth group
    (``bc.model.reference_scoop``, ``reference_bins``), and ``reference_edges_m`` the groups' edges;
    ``fallback_scoop_m`` (L, 5): the demos' median scoop the runtime falls back on (``bc.model.fallback_scoop``)."""
    config_doc = {
        "kind": POLICY_KIND,
        "representation": rep_cfg.model_dump(mode="json"),
        "bc": cfg.model_dump(mode="json"),
        "foods": list(foods),
        "max_steps": int(max_steps),
        "default_scoop_xy": [float(v) for v in default_xy],
        "default_anchor_m": [float(v) for v in (default_anchor_m or [0.0, 0.0, 0.0])[:3]],
        "default_level_m": float(default_level_m),
        "train_radius_m": float(train_radius_m),
        "train_room_m": float(train_room_m),
        "demos": demos,
    }
    if reference_scoop_m is not None:  # one group: its table alone (the format before reference_bins)
        tables = [[[float(v) for v in row] for row in ref] for ref in reference_scoop_m]
        if len(tables) == 1:
            config_doc["reference_scoop_m"] = tables[0]
        else:
            config_doc["reference_scoops_m"] = tables
            config_doc["reference_edges_m"] = [float(e) for e in reference_edges_m or []]
    if fallback_scoop_m is not None:
        config_doc["fallback_scoop_m"] = [[float(v) for v in row] for row in fallback_scoop_m]
    model.eval()
    save_checkpoint(folder, model, config_doc, meta, dtype=torch.float16 if cfg.storage == "fp16" else None)
    return config_doc


def train_bc(
    cfg: BCTrainConfig,
    rep: RepresentationModel,
    rep_cfg: RepresentationTrainConfig,
    foods: list[str],
    out: Path,
    *,
    representation_source: str,
    progress: bool = True,
    log: Callable[[str], None] = print,
    segmenter: Segmenter | None = None,
) -> BCResult:
    """Train BC on ``rep`` into ``out`` (metrics.csv, summary.json, policy/). ``rep`` is modified in
    place (its z heads are fine-tuned)."""
    from tqdm import tqdm

    torch.set_num_threads(cfg.optim.threads)
    policy_dir = out / "policy"
    if (policy_dir / "checkpoint.json").exists():
        raise CheckpointError(f"{policy_dir} exists: choose another --out (a trained policy is never overwritten)")
    t_start = time.perf_counter()
    o = cfg.optim
    seg = segmenter or ClassicalSegmenter()
    size = rep_cfg.encoder.input_size_px
    rep.eval()
    try:
        with DemoFile(cfg.data.demos) as f:
            train_names = demo_names(f, cfg.data.train_filter, cfg.data.success_only)
            valid_names = demo_names(f, cfg.data.valid_filter, False) if cfg.data.valid_filter else []
    except (OSError, DemoFormatError) as err:
        raise DataError(f"data.demos {cfg.data.demos}: {err} (record demos with imrl-record)") from None
    k = cfg.model.frames
    heading = cfg.model.anchor_heading
    copies = cfg.data.augment_copies
    torch.manual_seed(o.seed + 1)  # the augmented copies' draws (Augment uses the global RNG)
    anchor_z, rim_over_floor = cfg.model.anchor_z, cfg.model.level_rim_over_floor_m
    train = load_bc_data(cfg.data.demos, train_names, rep.encoder, size, k, seg, progress, heading,
                         Augment(cfg.data.augment, size) if copies else None, copies, anchor_z, rim_over_floor)
    valid = None
    if valid_names:
        valid = load_bc_data(cfg.data.demos, valid_names, rep.encoder, size, k, seg, progress, heading,
                             anchor_z=anchor_z, rim_over_floor=rim_over_floor)
    defaults = SceneDefaults.of(train)
    for part in (train, valid):
        if part is not None:
            defaults.fill(part)
    train_room = float(np.nanmedian(train.room)) if train.room and not np.isnan(train.room).all() else 0.0
    if cfg.model.room_scale:
        if train_room <= 0.0:
            raise DataError(f"{cfg.data.demos}: bc.model.room_scale needs the bowl's rim in the demos' first frames; "
                            "no training demo's anchor measured one")
        for part in (train, valid):
            if part is not None:
                part.hscale = _demo_scales(part, train_room)
    if cfg.model.reference_scoop:
        train.reference, train.reference_edges = reference_scoops(train, cfg.model.reference_bins)
        if valid is not None:
            valid.reference, valid.reference_edges = train.reference, train.reference_edges
    log(f"BC data: {len(train_names)} train demos ({len(train)} steps), {len(valid_names)} valid demos; "
        f"scoop point found in {sum(train.scoop_point_found)}/{len(train_names)} train demos"
        + (f"; {copies} augmented copies of every training frame" if copies else ""))
    torch.manual_seed(o.seed)
    model = policy_model_from(rep, cfg.model, size)
    with torch.no_grad():
        _normalise(model, cfg, train)
    opt = _optimizer(model, cfg)
    out.mkdir(parents=True, exist_ok=True)
    history: list[dict[str, Any]] = []
    steps = max(1, math.ceil(len(train) / o.batch_size))
    gen = torch.Generator().manual_seed(o.seed)
    bar = tqdm(range(o.epochs), desc="BC", unit="epoch", disable=not progress, dynamic_ncols=True)
    for epoch in bar:
        model.bc.train()
        perm = torch.randperm(len(train), generator=gen)
        tot = {"nll": 0.0, "progress_bce": 0.0}
        for s in range(steps):
            idx = perm[s * o.batch_size : (s + 1) * o.batch_size]
            noise = torch.randn((len(idx), k, 6), generator=gen) * o.q_noise_rad if o.q_noise_rad > 0 else None
            tip_noise = torch.randn((len(idx), k, TIP_DIM), generator=gen) * torch.tensor(
                [o.tip_noise_m] * 3 + [o.q_noise_rad] * 2)
            out_b, ref = _forward(model, cfg, train, idx, noise, tip_noise, gen)
            loss_nll = nll(out_b.mixture, model.bc.action_norm.normalize(_targets(cfg, train, idx, ref)))
            loss_p = F.binary_cross_entropy_with_logits(out_b.progress_logit, train.progress[idx])
            loss = loss_nll + o.progress_weight * loss_p
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            tot["nll"] += float(loss_nll.detach())
            tot["progress_bce"] += float(loss_p.detach())
        row: dict[str, Any] = {"epoch": epoch + 1, **{key: v / steps for key, v in tot.items()}}
        if (epoch + 1) % o.eval_every == 0 or epoch + 1 == o.epochs:
            if valid is not None:
                row.update({f"valid_{key}": v for key, v in evaluate_bc(model, cfg, valid).items()})
            history.append(row)
        shown = ("nll", "valid_nll", "valid_action_mae_rad")
        bar.set_postfix({key: f"{v:.3f}" for key, v in row.items() if key in shown})
    bar.close()
    round_to_storage(model, cfg.storage)
    final = {f"train_{key}": v for key, v in evaluate_bc(model, cfg, train).items()}
    if valid is not None:
        final.update({f"valid_{key}": v for key, v in evaluate_bc(model, cfg, valid).items()})
    seconds = time.perf_counter() - t_start
    max_steps = math.ceil(cfg.model.max_steps_factor * max(train.lengths))
    demos = {"path": cfg.data.demos, "train": train_names, "valid": valid_names}
    meta = {"history": history, "final": final, "bc_seconds": seconds, "representation": representation_source}
    config_doc = save_policy(policy_dir, model, rep_cfg, cfg, foods, max_steps, defaults.xy.tolist(), demos, meta,
                             default_anchor_m=defaults.anchor.tolist(), default_level_m=defaults.level,
                             train_radius_m=defaults.radius, train_room_m=train_room,
                             reference_scoop_m=None if train.reference is None else [r.tolist()
                                                                                     for r in train.reference],
                             reference_edges_m=train.reference_edges,
                             fallback_scoop_m=reference_scoop(train).tolist() if cfg.model.fallback_scoop else None)
    write_csv(out / "metrics.csv", history)
    (out / "summary.json").write_text(json.dumps({"final": final, "seconds": seconds, "history": history,
                                                  "policy": str(policy_dir), "config": config_doc}, indent=2))
    log("BC final: " + ", ".join(f"{key} {v:.4g}" for key, v in final.items()))
    return BCResult(out, policy_dir, history, seconds, model)
