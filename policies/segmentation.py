"""Target-food mask: where the food is in an RGB image of a bowl on a table.

Three sources, one contract (``Segmenter.segment(image (H, W, 3) uint8 RGB) -> (H, W) bool``):

- **Ground truth (simulation).** The sim renders the mask itself (MuJoCo segmentation of the food
  geoms: ``Cameras.render_mask``, the ``masks`` of a food-image file, the ``*_food_mask`` of a demo);
  it is used as is and no segmenter runs.
- **``ClassicalSegmenter``** (scipy + scikit-image, no learned weights) for images without ground
  truth. The algorithm (all colours in CIE Lab of the sRGB image; parameters in ``ClassicalParams``):

  1. *Table.* Its colour is the median, in linear RGB, of the 3-px image border (pixels that are
     not black, not clipped, and within dE 20 of the border's median). A pixel is table when its
     Lab colour (L weighted 0.3) lies within 8 of the table's *shading curve* ``clip(k * table)``,
     k in [0.2, 1.3 / max channel]: the same surface dimmer or brighter, including the hue shift
     of a clipped red channel under strong light.
  2. *Bowl.* The non-table pixels (opened 3x3) form components; those touching the image border
     are dropped unless they reach the central 8x8 window (the camera looks at the bowl), and the
     bowl region is the convex hull of the rest (the image of a convex bowl is convex). None: the
     image has no bowl and the mask is empty (``ClassicalResult.reason`` says so).
  3. *Bowl colours.* The 3-px band inside the bowl outline (rim, outer wall) gives up to 200
     reference colours, each also dimmed to 0.5 and 0.7 in linear RGB (shaded inner walls).
  4. *Candidate food.* Inside the band, a pixel is candidate food when its smoothed colour (Gaussian
     sigma 0.7 px on the sRGB channels; L weighted 0.5) is farther than 12 from every bowl colour,
     or when its texture is above 2: the particles' texture, ``sqrt`` of the smaller eigenvalue of
     the structure tensor of L (sigma 0.7 px, window sigma 1.5 px), which is small on smooth walls
     and along straight or gently curved rims. Opened twice, components under 15 % of the largest
     dropped, holes filled.
  5. *Per-image colour models.* Twice: food seeds = the candidate eroded by 3 px, bowl seeds = the
     band plus the bowl region outside the candidate dilated by 1 px; every pixel goes to the class
     of its nearest seed (1-NN over 200 samples of each, in [L, a, b, 3 x texture]); the score
     ``d_bowl - d_food`` is smoothed (sigma 1 px) and thresholded at 0, then cleaned as in 4.
  6. *Boundary.* Watershed on the colour gradient (Sobel of the smoothed Lab) from the food seeds
     (eroded 4 px) and the bowl seeds (outside, band, and the rest of the bowl region), holes filled.
  7. *See-through bowl.* When 30 % of the upper half of the band has the table's hue (within 20
     deg, chroma/L > 0.04), the bowl shows the table through it, and so the food through its wall,
     which is not the food to scoop. The food colours are split in two (k-means); when the lower
     cluster (>= 10 % of the pixels) sits > 0.2 food heights below the upper one, differs by dE > 5
     and is washed out (chroma/L < 0.7 x the upper's, or the food is neutral) it is dropped and the
     largest component kept.

  Tuned on the training split of ``data/food_images.hdf5``; measured IoU (``imrl-segment-eval``) in
  the README. Known limits: white food in a white bowl seen from the side, food seen through a
  transparent wall when its colour barely changes, a neutral (grey/white) table.
- **``SamSegmenter``** (``policies/segmentation_sam.py``, also importable from here): Segment Anything
  with weights from a path the user gives (nothing is downloaded, no fallback), prompted with the
  bowl region of steps 1-2 and a point inside the classical food mask.

``iou`` compares masks; ``evaluate`` scores a segmenter over a labelled set, overall and per group.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi
from scipy.cluster.vq import kmeans2
from scipy.spatial import cKDTree
from skimage.color import rgb2lab
from skimage.morphology import convex_hull_image
from skimage.segmentation import watershed

__all__ = [
    "ClassicalParams",
    "ClassicalResult",
    "ClassicalSegmenter",
    "GroupIoU",
    "SegmentationReport",
    "Segmenter",
    "SegmenterError",
    "check_image",
    "evaluate",
    "iou",
]

Image = NDArray[np.uint8]
Mask = NDArray[np.bool_]
Floats = NDArray[np.float64]


class SegmenterError(ValueError):
    """A segmenter cannot run (bad image, missing or wrong checkpoint); the message says how to fix it."""


@runtime_checkable
class Segmenter(Protocol):
    def segment(self, image: Image) -> Mask:
        """image: (H, W, 3) uint8 RGB. Returns the target-food mask, (H, W) bool."""
        ...


def iou(pred: Any, gt: Any) -> float:
    """Intersection over union of two masks of the same shape (any dims; nonzero = True).

    Two empty masks agree perfectly: IoU 1.0 (an image without food, correctly left empty).
    Raises SegmenterError on a shape mismatch.
    """
    p, g = np.asarray(pred, dtype=bool), np.asarray(gt, dtype=bool)
    if p.shape != g.shape:
        raise SegmenterError(f"iou: prediction of shape {p.shape} and ground truth of shape {g.shape} differ")
    union = int(np.count_nonzero(p | g))
    return 1.0 if union == 0 else int(np.count_nonzero(p & g)) / union


def check_image(image: Any) -> Image:
    """image as an (H, W, 3) uint8 array, or SegmenterError saying how to convert it."""
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise SegmenterError(
            f"expected an (H, W, 3) uint8 RGB image, got shape {a.shape} dtype {a.dtype}; "
            "convert a float image in [0, 1] with (img * 255).round().astype(np.uint8) and drop any alpha channel"
        )
    if min(a.shape[:2]) < 24:
        raise SegmenterError(f"image of {a.shape[0]}x{a.shape[1]} px is too small: the segmenters need >= 24 px a side")
    return a


@dataclass(frozen=True)
class ClassicalParams:
    """Parameters of ``ClassicalSegmenter``, by step of the module docstring. Lengths in pixels (tuned
    on 128-px images), colour distances in Lab units, texture in L units per pixel."""

    border_px: int = 3  # 1: width of the image border the table colour is read from
    table_de: float = 8.0  # 1: a pixel this close to the table's shading curve is table
    table_l_weight: float = 0.3  # 1: weight of L in that distance (brightness varies most)
    table_max_gain: float = 1.3  # 1: brightest point of the curve, over the table's largest channel
    ring_px: int = 3  # 3: width of the band inside the bowl outline
    smooth_sigma: float = 0.7  # 4: Gaussian smoothing of the sRGB image before colour comparisons
    l_weight: float = 0.5  # 3-5: weight of L in the food / bowl colour distances
    shading: tuple[float, ...] = (0.5, 0.7)  # 3: linear-RGB dimmings added to the bowl colours
    n_ref: int = 200  # 3, 5: colour samples per class
    colour_de: float = 12.0  # 4: candidate food is farther than this from every bowl colour ...
    texture_min: float = 2.0  # 4: ... or more textured than this
    texture_weight: float = 3.0  # 5: weight of texture beside L, a, b
    open_iter: int = 2  # 4: openings of the candidate
    min_component: float = 0.15  # 4, 5: components below this share of the largest are dropped
    seed_depth: int = 3  # 5: food seeds lie this deep inside the food
    rounds: int = 2  # 5: rounds of per-image colour models
    score_sigma: float = 1.0  # 5: smoothing of the score d_bowl - d_food
    watershed_depth: int = 4  # 6: watershed food markers lie this deep inside the food
    see_through_share: float = 0.3  # 7: share of the upper band with the table's hue
    split_rows: float = 0.2  # 7: the lower cluster sits this many food heights below the upper one
    split_de: float = 5.0  # 7: and differs by more than this
    split_chroma: float = 0.7  # 7: and has less than this times the upper cluster's chroma / L
    neutral_chroma: float = 0.15  # 7: (or the upper one's chroma / L is below this: neutral food)


@dataclass(frozen=True)
class ClassicalResult:
    """What ``ClassicalSegmenter.analyse`` found: food and bowl region, (H, W) bool each; whether the
    bowl was judged see-through; ``reason`` is empty, or says why ``food`` is empty."""

    food: Mask
    bowl: Mask
    see_through: bool
    reason: str


def _lin(rgb: Floats) -> Floats:
    return np.asarray(np.clip(rgb, 0, 1) ** 2.2)


def _lab(lin: Floats) -> Floats:
    """Linear RGB (..., 3) in [0, 1] -> Lab (..., 3)."""
    flat = lin.reshape(-1, 1, 3) ** (1 / 2.2)
    return np.asarray(rgb2lab(flat)).reshape(lin.shape)


def _sample(a: Floats, n: int) -> Floats:
    return a if len(a) <= n else a[np.linspace(0, len(a) - 1, n).astype(int)]


def _keep_big(m: Mask, share: float, min_px: int = 10) -> Mask:
    """Components of m of at least ``share`` of the largest one's area (and min_px)."""
    lbl, n = ndi.label(m)
    if n == 0:
        return m
    size = np.asarray(ndi.sum(m, lbl, np.arange(1, n + 1)))
    keep = np.flatnonzero(size >= max(share * size.max(), min_px)) + 1
    return np.isin(lbl, keep)


def _seeds(m: Mask, depth: float) -> Mask:
    """Pixels >= depth px inside m; a component thinner than that keeps its most interior pixels."""
    dt = np.asarray(ndi.distance_transform_edt(m))
    out = dt >= depth
    lbl, n = ndi.label(m)
    if n:
        peak = np.concatenate([[0.0], np.asarray(ndi.maximum(dt, lbl, np.arange(1, n + 1)))])
        thin = (peak[lbl] < depth) & m
        out |= thin & (dt >= np.maximum(peak[lbl] - 0.5, 1.0))
    return out


def _hue_chroma(lab: Floats) -> tuple[Floats, Floats]:
    """Hue [deg] and chroma over lightness (unitless) of Lab colours (..., 3)."""
    return np.degrees(np.arctan2(lab[..., 2], lab[..., 1])), np.hypot(lab[..., 1], lab[..., 2]) / np.maximum(
        lab[..., 0], 1.0
    )


class ClassicalSegmenter:
    """Bowl detection, then food vs bowl inside it (the algorithm is in the module docstring)."""

    name = "classical"

    def __init__(self, params: ClassicalParams | None = None) -> None:
        self.params = params or ClassicalParams()

    def segment(self, image: Image) -> Mask:
        """image: (H, W, 3) uint8 RGB. Returns the food mask (H, W) bool; empty when no bowl is found."""
        return self.analyse(image).food

    def analyse(self, image: Image) -> ClassicalResult:
        """Like ``segment``, with the bowl region and the reason for an empty mask."""
        img = check_image(image)
        p = self.params
        lin = _lin(img.astype(np.float64) / 255.0)
        lab = _lab(lin)
        empty = np.zeros(img.shape[:2], dtype=bool)
        table = self._table_colour(img, lab)
        if table is None:
            return ClassicalResult(empty, empty, False, "no dominant table colour on the image border")
        bowl = self._bowl_region(lab, table)
        if not bowl.any():
            return ClassicalResult(empty, empty, False, "no bowl: nothing but table at the image centre")
        ring = bowl & ~ndi.binary_erosion(bowl, iterations=p.ring_px)
        inner = bowl & ~ring
        srgb_s = np.stack([ndi.gaussian_filter(img[..., c] / 255.0, p.smooth_sigma) for c in range(3)], -1)
        lin_s = _lin(srgb_s)
        sm = _lab(lin_s)
        w = np.array([p.l_weight, 1.0, 1.0])
        ref_lin = _sample(lin_s[ring], p.n_ref)
        ref = _lab(np.concatenate([ref_lin] + [ref_lin * g for g in p.shading])) * w
        dist = np.zeros(bowl.shape)
        dist[inner] = cKDTree(ref).query(sm[inner] * w)[0]
        tex = self._texture(lab[..., 0])
        cand = inner & ((dist > p.colour_de) | (tex > p.texture_min))
        food = ndi.binary_fill_holes(_keep_big(ndi.binary_opening(cand, iterations=p.open_iter), p.min_component))
        feat = np.concatenate([sm * w, p.texture_weight * tex[..., None]], -1)
        for _ in range(p.rounds):
            fs, bs = _seeds(food, p.seed_depth), ring | (inner & ~ndi.binary_dilation(food))
            if not fs.any() or not bs.any():
                break
            score = np.zeros(bowl.shape)
            d_food = cKDTree(_sample(feat[fs], p.n_ref)).query(feat[inner])[0]
            score[inner] = cKDTree(_sample(feat[bs], p.n_ref)).query(feat[inner])[0] - d_food
            score = ndi.gaussian_filter(score, p.score_sigma)
            food = ndi.binary_fill_holes(_keep_big(ndi.binary_opening(inner & (score > 0)), p.min_component))
        if food.any():
            grad = np.sqrt(sum(ndi.sobel(sm[..., c], 0) ** 2 + ndi.sobel(sm[..., c], 1) ** 2 for c in range(3)))
            markers = np.zeros(bowl.shape, np.int32)
            markers[~bowl | ring | (inner & ~ndi.binary_dilation(food))] = 1
            markers[_seeds(food, p.watershed_depth)] = 2
            food = ndi.binary_fill_holes(watershed(grad, markers) == 2)
        see_through = self._see_through(lab, table, bowl, ring)
        if see_through and food.sum() >= 50:
            food = self._drop_seen_through_wall(food, sm)
        reason = "" if food.any() else "bowl found but nothing in it differs from the bowl"
        return ClassicalResult(np.asarray(food, dtype=bool), bowl, see_through, reason)

    def _table_colour(self, img: Image, lab: Floats) -> Floats | None:
        """Linear RGB (3,) of the dominant border colour, or None when the border has none."""
        b = self.params.border_px
        border = np.zeros(img.shape[:2], dtype=bool)
        border[:b], border[-b:], border[:, :b], border[:, -b:] = True, True, True, True
        ok = border & (lab[..., 0] > 10) & (img.max(-1) < 250)
        if ok.sum() < 0.25 * border.sum():
            return None
        near = ok & (np.linalg.norm(lab - np.median(lab[ok], 0), axis=-1) < 20)
        if near.sum() < 0.25 * border.sum():
            return None
        return np.asarray(np.median(_lin(img[near].astype(np.float64) / 255.0), 0))

    def _bowl_region(self, lab: Floats, table: Floats) -> Mask:
        p = self.params
        gains = np.geomspace(0.2, p.table_max_gain / max(float(table.max()), 1e-3), 32)
        w = np.array([p.table_l_weight, 1.0, 1.0])
        curve = _lab(np.clip(gains[:, None] * table[None], 0, 1)) * w
        h, wd = lab.shape[:2]
        not_table = cKDTree(curve).query((lab * w).reshape(-1, 3))[0].reshape(h, wd) >= p.table_de
        fg = ndi.binary_opening(not_table, structure=np.ones((3, 3)))
        lbl, n = ndi.label(fg)
        if n == 0:
            return np.zeros((h, wd), dtype=bool)
        size = np.asarray(ndi.sum(fg, lbl, np.arange(n + 1)))
        keep = size >= 4
        keep[0] = False
        keep[np.unique(np.concatenate([lbl[0], lbl[-1], lbl[:, 0], lbl[:, -1]]))] = False
        centre = np.unique(lbl[h // 2 - 4 : h // 2 + 4, wd // 2 - 4 : wd // 2 + 4])
        keep[centre[centre > 0]] = True
        sel = keep[lbl]
        return np.asarray(convex_hull_image(sel), dtype=bool) if sel.any() else sel

    @staticmethod
    def _texture(lum: Floats) -> Floats:
        """sqrt of the smaller structure-tensor eigenvalue of L (H, W) [L units / px]."""
        gr, gc = ndi.gaussian_filter(lum, 0.7, order=(1, 0)), ndi.gaussian_filter(lum, 0.7, order=(0, 1))
        jrr, jcc, jrc = (ndi.gaussian_filter(v, 1.5) for v in (gr * gr, gc * gc, gr * gc))
        half_tr = (jrr + jcc) / 2
        small = half_tr - np.sqrt(np.maximum(half_tr**2 - (jrr * jcc - jrc**2), 0))
        return np.asarray(np.sqrt(np.maximum(small, 0)))

    def _see_through(self, lab: Floats, table: Floats, bowl: Mask, ring: Mask) -> bool:
        """True when the upper half of the bowl outline mostly shows the table's hue."""
        rows = np.flatnonzero(bowl.any(1))
        upper = ring.copy()
        upper[int(rows[0] + 0.5 * (rows[-1] - rows[0])) :] = False
        t_hue, t_chroma = _hue_chroma(_lab(table[None])[0])
        if not upper.any() or t_chroma < 0.1:
            return False
        hue, chroma = _hue_chroma(lab[upper])
        near = (np.abs((hue - t_hue + 180) % 360 - 180) < 20) & (chroma > 0.04)
        return bool(near.mean() >= self.params.see_through_share)

    def _drop_seen_through_wall(self, food: Mask, sm: Floats) -> Mask:
        p = self.params
        rows = np.nonzero(food)[0].astype(np.float64)
        centres, label = kmeans2(sm[food], 2, minit="++", seed=0)
        counts = np.bincount(label, minlength=2)
        if counts.min() < 0.1 * len(label):
            return food
        mean_row = np.array([rows[label == k].mean() for k in (0, 1)])
        lo = int(np.argmax(mean_row))
        _, chroma = _hue_chroma(centres)
        washed = chroma[1 - lo] <= p.neutral_chroma or chroma[lo] < p.split_chroma * chroma[1 - lo]
        offset = abs(mean_row[0] - mean_row[1]) / (rows.max() - rows.min() + 1)
        if not (offset > p.split_rows and np.linalg.norm(centres[0] - centres[1]) > p.split_de and washed):
            return food
        kept = food.copy()
        kept[tuple(np.array(np.nonzero(food))[:, label == lo])] = False
        lbl, n = ndi.label(ndi.binary_opening(kept))
        if n == 0:
            return food
        largest = np.argmax(np.asarray(ndi.sum(kept, lbl, np.arange(1, n + 1)))) + 1
        return np.asarray(ndi.binary_fill_holes(lbl == largest), dtype=bool)


@dataclass(frozen=True)
class GroupIoU:
    """Mean IoU over the images of one group value, and how many images it has."""

    mean: float
    n: int


@dataclass(frozen=True)
class SegmentationReport:
    """per_image: (N,) IoU of each image; mean: their mean; groups: group -> value name -> GroupIoU;
    seconds_per_image: mean wall time of one ``segment`` call [s]; n_empty: images predicted empty."""

    per_image: Floats
    mean: float
    groups: dict[str, dict[str, GroupIoU]] = field(default_factory=dict)
    seconds_per_image: float = math.nan
    n_empty: int = 0


def evaluate(
    segmenter: Segmenter,
    images: Sequence[Image] | Image,
    masks: Sequence[Mask] | Mask,
    groups: Mapping[str, NDArray[np.integer[Any]]] | None = None,
    names: Mapping[str, Sequence[str]] | None = None,
    progress: Callable[[int], None] | None = None,
) -> SegmentationReport:
    """IoU of ``segmenter`` on every image, overall and per group value.

    images: (N, H, W, 3) uint8 RGB; masks: (N, H, W) bool ground truth; groups: name -> (N,) int
    labels (e.g. food, bowl, property indices); names: name -> the label names (index i -> names[i];
    without it the value itself is the name); progress: called with the number of images done.
    """
    n = len(images)
    if len(masks) != n:
        raise SegmenterError(f"evaluate: {n} images but {len(masks)} masks")
    labels = {g: np.asarray(v) for g, v in (groups or {}).items()}
    for g, v in labels.items():
        if v.shape != (n,):
            raise SegmenterError(f"evaluate: group {g!r} has shape {v.shape}, expected ({n},)")
    scores = np.zeros(n)
    spent, n_empty = 0.0, 0
    for i in range(n):
        t0 = time.perf_counter()
        pred = segmenter.segment(np.asarray(images[i]))
        spent += time.perf_counter() - t0
        scores[i] = iou(pred, masks[i])
        n_empty += not np.any(pred)
        if progress is not None:
            progress(i + 1)
    report: dict[str, dict[str, GroupIoU]] = {}
    for g, v in labels.items():
        table = list((names or {}).get(g, []))
        report[g] = {}
        for u in np.unique(v):
            key = table[int(u)] if 0 <= int(u) < len(table) else str(u)
            report[g][key] = GroupIoU(float(scores[v == u].mean()), int((v == u).sum()))
    mean = float(scores.mean()) if n else math.nan
    return SegmentationReport(scores, mean, report, spent / n if n else math.nan, n_empty)


def __getattr__(name: str) -> Any:
    """``SamSegmenter``, ``SamResult``, ``choose_food_mask``, ``SAM_CHECKPOINTS`` live in
    ``policies.segmentation_sam`` (it imports this module); importing them from here works too."""
    if name in ("SamSegmenter", "SamResult", "choose_food_mask", "SAM_CHECKPOINTS"):
        from policies import segmentation_sam

        return getattr(segmentation_sam, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
