"""Datasets of the representation stage: labelled food images, real photos, demonstration sequences,
the P x K batch sampler, and the paper's augmentations.

Food images come from ``imrl-food-images`` (HDF5; layout in ``imrl_ctrl/sim/food_images.py``) or
from a folder of real photographs described by a CSV (``file,food_type,property,fullness``).
Demonstrations come from ``imrl-record`` (robomimic layout, read with h5py alone).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, replace
from pathlib import Path

import h5py
import numpy as np
import torch
from numpy.typing import NDArray
from torchvision.transforms.v2 import functional as TF  # noqa: N812

from policies.config import AugmentConfig
from policies.vocab import FOOD_IMAGES_FORMAT, PROPERTIES


class DataError(ValueError):
    """A data file is missing, malformed or unfinished; the message says which and how to fix it."""


@dataclass(frozen=True)
class FoodImages:
    """Labelled food images held in memory.

    images: (N, S, S, 3) uint8 RGB; masks: (N, S, S) bool target food, or None (photos without
    masks); food, property: (N,) int64 indices into ``foods`` / ``PROPERTIES``; fullness: (N,)
    float32 in [0, 1]; heldout: (N,) bool, the test split; group: (N,) int64, images that share a
    scene share a group; bowl: (N,) int64 index into ``bowls`` (-1 unknown).
    """

    images: NDArray[np.uint8]
    masks: NDArray[np.bool_] | None
    food: NDArray[np.int64]
    property: NDArray[np.int64]
    fullness: NDArray[np.float32]
    heldout: NDArray[np.bool_]
    group: NDArray[np.int64]
    bowl: NDArray[np.int64]
    foods: tuple[str, ...]
    bowls: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def subset(self, which: NDArray[np.bool_] | NDArray[np.int64]) -> FoodImages:
        return replace(
            self,
            images=self.images[which],
            masks=None if self.masks is None else self.masks[which],
            food=self.food[which],
            property=self.property[which],
            fullness=self.fullness[which],
            heldout=self.heldout[which],
            group=self.group[which],
            bowl=self.bowl[which],
        )


def load_food_images(path: str | Path) -> FoodImages:
    """Read an ``imrl-food-images`` file."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"food-image file {p} does not exist; render it with `imrl-food-images --out {p}`")
    try:
        f = h5py.File(p, "r")
    except OSError as err:
        raise DataError(f"{p} is not an HDF5 file ({err}); render it with `imrl-food-images`") from None
    with f:
        if f.attrs.get("format") != FOOD_IMAGES_FORMAT:
            raise DataError(f"{p}: not an imrl-food-images file (attrs['format'] is {f.attrs.get('format')!r})")
        if not bool(f.attrs.get("complete", False)):
            raise DataError(f"{p}: the rendering did not finish; render it again with `imrl-food-images --overwrite`")
        missing = [k for k in ("images", "masks", "food", "property", "fullness", "heldout", "scene") if k not in f]
        if missing:
            raise DataError(f"{p}: missing datasets {missing}")
        props = tuple(json.loads(f.attrs["properties"]))
        if props != PROPERTIES:
            raise DataError(f"{p}: properties {props} differ from {PROPERTIES}")
        return FoodImages(
            images=f["images"][()],
            masks=f["masks"][()],
            food=f["food"][()].astype(np.int64),
            property=f["property"][()].astype(np.int64),
            fullness=f["fullness"][()].astype(np.float32),
            heldout=f["heldout"][()].astype(bool),
            group=f["scene"][()].astype(np.int64),
            bowl=f["bowl"][()].astype(np.int64) if "bowl" in f else np.full(f["food"].shape[0], -1, np.int64),
            foods=tuple(json.loads(f.attrs["foods"])),
            bowls=tuple(json.loads(f.attrs.get("bowls", "[]"))),
        )


def load_real_photos(csv_path: str | Path, size_px: int, heldout_fraction: float = 0.2, seed: int = 0) -> FoodImages:
    """A folder of labelled photographs: a CSV with a header ``file,food_type,property,fullness``
    (file relative to the CSV's folder; property one of PROPERTIES; fullness in [0, 1]). Each
    photo is centre-cropped to a square and resized to ``size_px``; ``heldout_fraction`` of the
    photos (drawn with ``seed``) form the test split. Errors name the row."""
    from PIL import Image, UnidentifiedImageError

    p = Path(csv_path)
    if not p.is_file():
        raise DataError(f"photo list {p} does not exist (a CSV with header file,food_type,property,fullness)")
    with p.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    need = {"file", "food_type", "property", "fullness"}
    if not rows or not need <= set(rows[0]):
        raise DataError(f"{p}: needs a header with columns {sorted(need)} and at least one row")
    foods = tuple(sorted({r["food_type"] for r in rows}))
    images, food, prop, full = [], [], [], []
    for line, r in enumerate(rows, start=2):
        if r["property"] not in PROPERTIES:
            raise DataError(f"{p} line {line}: property {r['property']!r} is not one of {', '.join(PROPERTIES)}")
        try:
            fv = float(r["fullness"])
        except ValueError:
            raise DataError(f"{p} line {line}: fullness {r['fullness']!r} is not a number in [0, 1]") from None
        if not 0.0 <= fv <= 1.0:
            raise DataError(f"{p} line {line}: fullness {fv} is outside [0, 1]")
        try:
            img = Image.open(p.parent / r["file"]).convert("RGB")
        except (OSError, UnidentifiedImageError) as err:
            raise DataError(f"{p} line {line}: cannot read image {r['file']!r} ({err})") from None
        side = min(img.size)
        left, top = (img.size[0] - side) // 2, (img.size[1] - side) // 2
        img = img.crop((left, top, left + side, top + side)).resize((size_px, size_px), Image.Resampling.BILINEAR)
        images.append(np.asarray(img, dtype=np.uint8))
        food.append(foods.index(r["food_type"]))
        prop.append(PROPERTIES.index(r["property"]))
        full.append(fv)
    n = len(images)
    heldout = np.zeros(n, dtype=bool)
    heldout[np.random.default_rng(seed).permutation(n)[: round(heldout_fraction * n)]] = True
    return FoodImages(
        images=np.stack(images),
        masks=None,
        food=np.array(food, np.int64),
        property=np.array(prop, np.int64),
        fullness=np.array(full, np.float32),
        heldout=heldout,
        group=np.arange(n, dtype=np.int64),
        bowl=np.full(n, -1, np.int64),
        foods=foods,
        bowls=(),
    )


def concat(a: FoodImages, b: FoodImages) -> FoodImages:
    """Both sets in one, with the union of their food vocabularies (b's groups renumbered)."""
    if a.images.shape[1:] != b.images.shape[1:]:
        raise DataError(f"image sizes differ: {a.images.shape[1:]} vs {b.images.shape[1:]}")
    foods = tuple(dict.fromkeys(a.foods + b.foods))
    remap = np.array([foods.index(f) for f in b.foods], dtype=np.int64)
    masks = None if a.masks is None or b.masks is None else np.concatenate([a.masks, b.masks])
    return FoodImages(
        images=np.concatenate([a.images, b.images]),
        masks=masks,
        food=np.concatenate([a.food, remap[b.food]]),
        property=np.concatenate([a.property, b.property]),
        fullness=np.concatenate([a.fullness, b.fullness]),
        heldout=np.concatenate([a.heldout, b.heldout]),
        group=np.concatenate([a.group, b.group + int(a.group.max(initial=-1)) + 1]),
        bowl=np.concatenate([a.bowl, np.full(len(b), -1, np.int64)]),
        foods=foods,
        bowls=a.bowls,
    )


def pk_batches(
    labels: NDArray[np.int64], p: int, k: int, steps: int, rng: np.random.Generator
) -> list[NDArray[np.int64]]:
    """``steps`` batches of P labels x K indices each (K drawn without replacement when a label has
    at least K items), so every batch holds positives and negatives for the triplet loss."""
    classes = np.unique(labels)
    if classes.size < 2:
        raise DataError(f"the triplet loss needs at least 2 physical properties in the training set, got {classes}")
    by_class = {int(c): np.flatnonzero(labels == c) for c in classes}
    batches = []
    for _ in range(steps):
        chosen = rng.choice(classes, size=min(p, classes.size), replace=False)
        idx = [rng.choice(by_class[int(c)], size=k, replace=by_class[int(c)].size < k) for c in chosen]
        batches.append(np.concatenate(idx))
    return batches


def to_float(images: NDArray[np.uint8] | torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 in [0, 1]."""
    t = torch.as_tensor(np.ascontiguousarray(images)) if isinstance(images, np.ndarray) else images
    return t.permute(0, 3, 1, 2).float().div_(255.0)


def resize(x: torch.Tensor, size_px: int) -> torch.Tensor:
    """(B, 3, H, W) -> (B, 3, size, size), bilinear with antialiasing."""
    if x.shape[-1] == size_px and x.shape[-2] == size_px:
        return x
    return TF.resize(x, [size_px, size_px], antialias=True)


class Augment:
    """The paper's augmentations, each image its own draw from torch's global RNG (seeded by the
    trainer): a random centre crop (a centred square of ``crop_scale`` of the side, resized back),
    a horizontal flip, colour jitter (brightness, contrast, saturation, hue) and a Gaussian blur.
    Two more, off in the paper's (0) and on in BC's (``bc.data.augment``): a random shift by up to
    ``shift_px`` before the crop, and a per-channel gain (``channel_gain``) after the jitter."""

    def __init__(self, cfg: AugmentConfig, size_px: int) -> None:
        self.cfg = cfg
        self.size_px = size_px

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, 3, H, W) float in [0, 1] -> (B, 3, size, size) float in [0, 1]."""
        c = self.cfg
        out = []
        side = x.shape[-1]
        for img in x:
            if c.shift_px > 0:  # DrQ's random shift: pad with the edge pixels, crop back at a random offset
                p = c.shift_px
                dx, dy = (int(v) for v in torch.randint(0, 2 * p + 1, (2,)))
                img = torch.nn.functional.pad(img[None], (p, p, p, p), mode="replicate")[0]
                img = img[:, dy : dy + x.shape[-2], dx : dx + side]
            s = float(torch.empty(1).uniform_(*c.crop_scale))
            img = TF.center_crop(img, [max(8, round(side * s))] * 2)
            img = TF.resize(img, [self.size_px] * 2, antialias=True)
            if float(torch.rand(1)) < c.hflip:
                img = TF.horizontal_flip(img)
            img = TF.adjust_brightness(img, 1.0 + float(torch.empty(1).uniform_(-c.brightness, c.brightness)))
            img = TF.adjust_contrast(img, 1.0 + float(torch.empty(1).uniform_(-c.contrast, c.contrast)))
            img = TF.adjust_saturation(img, 1.0 + float(torch.empty(1).uniform_(-c.saturation, c.saturation)))
            if c.hue > 0:
                img = TF.adjust_hue(img, float(torch.empty(1).uniform_(-c.hue, c.hue)))
            if c.channel_gain > 0:
                img = img * torch.empty(3, 1, 1).uniform_(1.0 - c.channel_gain, 1.0 + c.channel_gain)
            if float(torch.rand(1)) < c.blur_p:
                sigma = float(torch.empty(1).uniform_(*c.blur_sigma))
                img = TF.gaussian_blur(img, kernel_size=[5, 5], sigma=[sigma, sigma])
            out.append(img.clamp_(0.0, 1.0))
        return torch.stack(out)


@dataclass(frozen=True)
class Sequences:
    """Eye-in-hand frames of demonstrations: ``frames[d]`` (T_d, S, S, 3) uint8 of demo ``names[d]``."""

    frames: tuple[NDArray[np.uint8], ...]
    names: tuple[str, ...]

    def sample(
        self, rng: np.random.Generator, batch: int, n: int
    ) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
        """``batch`` sequences of ``n`` frames, each from one demo: the demo is cut into ``n`` equal
        spans, one frame is drawn from each (so the order is unambiguous), then the frames are
        shuffled. Returns frames (B, n, S, S, 3) and targets (B, n): each shuffled frame's original
        position in 0..n-1."""
        usable = [d for d, f in enumerate(self.frames) if f.shape[0] >= n]
        if not usable:
            raise DataError(f"no demonstration has {n} frames for the temporal loss")
        out, targets = [], []
        for d in rng.choice(usable, size=batch):
            t = self.frames[d].shape[0]
            edges = np.linspace(0, t, n + 1)
            idx = np.array([rng.integers(int(edges[i]), max(int(edges[i]) + 1, int(edges[i + 1]))) for i in range(n)])
            perm = rng.permutation(n)
            out.append(self.frames[d][idx[perm]])
            targets.append(perm)
        return np.stack(out), np.stack(targets).astype(np.int64)


def load_sequences(path: str | Path, split: str) -> Sequences:
    """Eye-in-hand frames of the demos in filter key ``mask/<split>`` (``train`` or ``valid``) of an
    ``imrl-record`` file (all demos when the file has no such key)."""
    from policies.demos import DemoFile, DemoFormatError

    try:
        with DemoFile(path) as demos:
            names = demos.demos(split if split in demos.filter_keys() else None)
            frames = tuple(demos.demo(name, ["eye_in_hand_rgb"]).obs["eye_in_hand_rgb"] for name in names)
    except (DemoFormatError, OSError) as err:
        raise DataError(f"demonstrations {path}: {err}") from None
    if not frames:
        raise DataError(f"{path}: no demonstrations in split {split!r}")
    return Sequences(frames, tuple(names))
