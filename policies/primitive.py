"""The Vis baseline: a scoop from visual information only, replayed open loop.

After Sundaresan et al.'s "Vis" (visual information only, no haptics): the environment camera's
first frame says where and in which direction to scoop, and a fixed motion primitive does the
rest, with no feedback from the eye-in-hand frames, the joints or the food. Here the visual part is
the same perception the anchored IMRL policy uses (``policies.scene_anchor``: the segmented food,
the interior-point scoop point, its heading and the bowl's rim, floor and radius from the RGB-D
frame), and the primitive is the demonstrations' scoop in that anchor's frame: each training demo's
tip targets relative to its own anchor, resampled to the median demo length, and their per-step
median. No learned representation, no temporal context, nothing food-specific.

At run time (``PrimitiveRuntime``) the primitive is placed on the anchor measured once per scoop,
scaled to a smaller bowl and kept inside the bowl exactly as the anchored policy is
(``policies.runtime.radius_scale``, ``bound_to_bowl``, and the floor bound over thin food,
``floor_clearance``, when the config it was fitted with sets ``bc.model.thin_food_submersion_m``),
and ``imrl_ctrl.policy_factory`` turns its tip poses into joint targets with the same handle bound
and IK. So the comparison with IMRL isolates what the learned, closed-loop part adds.

A primitive is a folder with one ``checkpoint.json`` (no tensors): ``imrl-train --stage vis``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from policies.bc import ANCHORED, TIP_DIM, action_from_target, target_from_action
from policies.checkpoint import CheckpointError
from policies.config import BCModelConfig
from policies.runtime import (
    FLOOR_CLEARANCE_M,
    RuntimeAction,
    bound_to_bowl,
    default_anchor,
    floor_clearance,
    measure_anchor,
    radius_scale,
)
from policies.scene_anchor import ScoopAnchor, measured_food_depth_m, scoop_anchor
from policies.segmentation import ClassicalSegmenter, Segmenter

#: bc.model.thin_food_floor_m's default: a primitive written before the option reads as the constant bound
_THIN_FOOD_FLOOR_M = float(BCModelConfig.model_fields["thin_food_floor_m"].default)
#: the ``kind`` of a primitive's checkpoint.json
PRIMITIVE_KIND = "vis-primitive"
PRIMITIVE_FORMAT = 1


class PrimitiveError(ValueError):
    """Demos a primitive cannot be fitted from."""


def resample(offsets: NDArray[np.float64], length: int) -> NDArray[np.float64]:
    """(n, D) steps linearly resampled to (length, D) over the same course (first and last kept)."""
    n = offsets.shape[0]
    if n < 2 or length < 2:
        raise PrimitiveError(f"resampling needs at least 2 steps in and out, got {n} -> {length}")
    src, dst = np.linspace(0.0, 1.0, n), np.linspace(0.0, 1.0, length)
    return np.stack([np.interp(dst, src, offsets[:, j]) for j in range(offsets.shape[1])], axis=1)


def median_scoop(rows: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """Demos' scoops (each (n_i, 5) tip poses in its anchor's frame) resampled to the median
    length and their per-step median, (L, 5): the reference scoop."""
    if not rows:
        raise PrimitiveError("a median scoop needs at least one demo")
    length = int(np.median([r.shape[0] for r in rows]))
    return np.asarray(np.median(np.stack([resample(r, length) for r in rows]), axis=0), dtype=np.float64)


def anchor_ref(anchor: ScoopAnchor, anchor_z: str, heading: bool) -> tuple[NDArray[np.float64], float]:
    """The anchor's reference pose (x, y, z, 0, heading or 0) and its level (``ScoopAnchor.reference``)."""
    point, level = anchor.reference(anchor_z)
    return np.array([*point, 0.0, anchor.heading_rad if heading else 0.0]), level


@dataclass(frozen=True)
class Primitive:
    """offsets (L, 5): the tip's pose per policy step relative to the anchor's reference (x along
    the heading with ``heading``), the median over ``demos``; anchor_z, heading: the anchor's frame
    (``bc.model``'s options of the same names); train_radius_m: the demos' mean bowl radius as the
    camera measured it; default_anchor_m (3,), default_level_m: the demos' mean reference and level,
    used where no food is found; default_xy: their mean image-space scoop point;
    thin_food_submersion_m, thin_food_floor_m: the run-time floor bound over thin food, as
    ``bc.model``'s options of the same names (None: the constant bound)."""

    offsets: NDArray[np.float64]
    anchor_z: str
    heading: bool
    train_radius_m: float
    default_anchor_m: tuple[float, float, float]
    default_level_m: float
    default_xy: tuple[float, float]
    demos: tuple[str, ...]
    thin_food_submersion_m: float | None = None
    thin_food_floor_m: float = _THIN_FOOD_FLOOR_M

    def config_doc(self) -> dict[str, Any]:
        return {
            "kind": PRIMITIVE_KIND,
            "format": PRIMITIVE_FORMAT,
            "offsets": [[round(float(v), 6) for v in row] for row in self.offsets],
            "anchor_z": self.anchor_z,
            "anchor_heading": self.heading,
            "train_radius_m": self.train_radius_m,
            "default_anchor_m": list(self.default_anchor_m),
            "default_level_m": self.default_level_m,
            "default_scoop_xy": list(self.default_xy),
            "max_steps": int(self.offsets.shape[0]),
            "demos": {"train": list(self.demos)},
            "thin_food_submersion_m": self.thin_food_submersion_m,
            "thin_food_floor_m": self.thin_food_floor_m,
        }

    def save(self, folder: str | Path, meta: dict[str, Any] | None = None) -> Path:
        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        path = out / "checkpoint.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"config": self.config_doc(), "meta": meta or {}}, indent=1))
        tmp.replace(path)
        return path

    @staticmethod
    def load(folder: str | Path) -> Primitive:
        path = Path(folder) / "checkpoint.json"
        try:
            cfg = json.loads(path.read_text())["config"]
            if cfg.get("kind") != PRIMITIVE_KIND:
                raise CheckpointError(f"{path}: a {cfg.get('kind')!r} checkpoint, not a {PRIMITIVE_KIND!r} one")
            offsets = np.asarray(cfg["offsets"], dtype=np.float64)
            shape_ok = offsets.ndim == 2 and offsets.shape[1] == TIP_DIM and offsets.shape[0] >= 2
            if not shape_ok or not np.isfinite(offsets).all():
                raise CheckpointError(f"{path}: offsets must be (L >= 2, {TIP_DIM}) finite numbers")
            a, xy = cfg["default_anchor_m"], cfg["default_scoop_xy"]
            sub = cfg.get("thin_food_submersion_m")
            return Primitive(offsets, str(cfg["anchor_z"]), bool(cfg["anchor_heading"]), float(cfg["train_radius_m"]),
                             (float(a[0]), float(a[1]), float(a[2])), float(cfg["default_level_m"]),
                             (float(xy[0]), float(xy[1])), tuple(cfg["demos"]["train"]),
                             None if sub is None else float(sub),
                             float(cfg.get("thin_food_floor_m", _THIN_FOOD_FLOOR_M)))
        except (OSError, json.JSONDecodeError) as err:
            raise CheckpointError(f"{path}: cannot read a primitive ({err})") from None
        except (KeyError, TypeError, IndexError) as err:
            raise CheckpointError(f"{path}: not a {PRIMITIVE_KIND!r} checkpoint (missing or bad {err})") from None


def fit_primitive(
    path: str | Path,
    names: list[str],
    *,
    anchor_z: str = "surface",
    heading: bool = True,
    segmenter: Segmenter | None = None,
) -> Primitive:
    """The primitive of the demos ``names`` in the demo file at ``path``: each demo's tip targets
    relative to the anchor measured in its first environment frame, resampled to the median demo
    length, and their per-step median. A demo whose first frame shows no food is left out."""
    from policies.demos import DemoFile  # here: h5py is for training, never for a runtime's process

    seg = segmenter or ClassicalSegmenter()
    rows: list[NDArray[np.float64]] = []
    refs, levels, radii, xys, used = [], [], [], [], []
    with DemoFile(path) as f:
        for name in names:
            d = f.demo(name, obs_keys=["env_rgb", "env_depth"])
            if d.num_samples < 2:
                continue
            K = np.asarray(d.attrs["env_camera_intrinsics"], dtype=np.float64).reshape(3, 3)
            T = np.asarray(d.attrs["env_camera_pose"], dtype=np.float64).reshape(4, 4)
            anchor = scoop_anchor(d.obs["env_rgb"][0], d.obs["env_depth"][0].astype(np.float32), K, T, seg)
            if anchor is None:
                continue
            ref, level = anchor_ref(anchor, anchor_z, heading)
            rows.append(action_from_target(np.asarray(d.tip_targets, dtype=np.float64), ref, ANCHORED))
            refs.append(ref[:3])
            levels.append(level)
            xys.append(anchor.xy)
            if anchor.radius_m > 0.0:
                radii.append(anchor.radius_m)
            used.append(name)
    if not rows:
        raise PrimitiveError(f"{path}: no demo among {len(names)} with food in its first frame to fit a primitive on")
    offsets = median_scoop(rows)
    mean_ref = np.mean(refs, axis=0)
    mean_xy = np.mean(xys, axis=0)
    return Primitive(offsets, anchor_z, heading, float(np.mean(radii)) if radii else 0.0,
                     (float(mean_ref[0]), float(mean_ref[1]), float(mean_ref[2])), float(np.mean(levels)),
                     (float(mean_xy[0]), float(mean_xy[1])), tuple(used))


class PrimitiveRuntime:
    """The Vis baseline step by step, with ``BCRuntime``'s interface as an anchored policy: ``act``
    returns a tip target (the primitive's next step on this scoop's anchor) and says done after the
    primitive's last step. The eye-in-hand frame and the joints are not read."""

    name = "vis"
    anchored = True

    def __init__(self, primitive: Primitive, *, segmenter: Segmenter | None = None) -> None:
        self.primitive = primitive
        self.max_steps = int(primitive.offsets.shape[0])
        self.train_demos = list(primitive.demos)
        self.default_xy = primitive.default_xy
        cfg = {"default_anchor_m": list(primitive.default_anchor_m), "default_level_m": primitive.default_level_m}
        self.default_anchor = default_anchor(cfg, primitive.anchor_z, primitive.default_xy)
        self.segmenter: Segmenter = segmenter or ClassicalSegmenter()
        self.reset()

    def reset(self, *, seed: int | None = None) -> None:
        """A new scoop: measure the anchor again at the next step, from the primitive's start."""
        self._anchor: ScoopAnchor | None = None
        self.scoop_point_found: bool | None = None
        self._step = 0
        self.floor_clearance_m = FLOOR_CLEARANCE_M  # this scoop's floor bound (``floor_clearance``) [m]

    @property
    def anchor(self) -> ScoopAnchor | None:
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
        """The primitive's next tip target on the anchor of the first environment frame since
        ``reset`` (env_depth and env_camera are needed then). Only that frame is read."""
        if self._anchor is None:
            self._anchor, self.scoop_point_found = measure_anchor(env_rgb, env_depth, env_camera, self.segmenter,
                                                                  self.default_anchor)
            self.floor_clearance_m = floor_clearance(
                measured_food_depth_m(self._anchor, self.scoop_point_found),
                self.primitive.thin_food_submersion_m, self.primitive.thin_food_floor_m)
        p = self.primitive
        ref, _ = anchor_ref(self._anchor, p.anchor_z, p.heading)
        offset = p.offsets[min(self._step, self.max_steps - 1)] * radius_scale(self._anchor, p.train_radius_m)
        tip_target = bound_to_bowl(target_from_action(offset, ref, ANCHORED), self._anchor, None,
                                   self.floor_clearance_m)
        self._step += 1
        done = self._step >= self.max_steps
        return RuntimeAction(q_target=None, progress=min(1.0, self._step / self.max_steps), done=done,
                             step=self._step, tip_target=tip_target)


def is_primitive(folder: str | Path) -> bool:
    """Whether ``folder`` holds a primitive (its checkpoint.json's kind), not a BC policy."""
    try:
        return json.loads((Path(folder) / "checkpoint.json").read_text())["config"]["kind"] == PRIMITIVE_KIND
    except (OSError, ValueError, KeyError, TypeError):
        return False
