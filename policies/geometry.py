"""Geometric representation of the IMRL scooping task: scooping point and bowl fullness.

The IMRL paper picks the scooping point on the segmented target-food mask by an interior-point
search that favours dense food away from the food's boundary, and describes the bowl state by its
fullness. The paper did not publish its exact equations nor the values of the neighbourhood size
``r`` and the boundary margin ``m``; what follows is this project's reading of it.

Notation: ``M`` is the binary food mask of shape (H, W) (``M(p) = 1`` where pixel ``p`` is target
food), ``N_r(p)`` the ``r x r`` pixel neighbourhood centred on ``p`` (``r`` odd), and ``d(p)`` the
Euclidean distance, in pixels, from the centre of ``p`` to the centre of the nearest non-food pixel,
where everything outside the image counts as non-food (a food pixel touching the background or the
image border has ``d = 1``).

Local density::

    D(p) = (1 / r^2) * sum_{q in N_r(p)} M(q)            (pixels outside the image count as 0)

Candidate set, with an optional region ``V`` the point may lie in (e.g. inside the bowl's inner
wall minus a spoon margin; ``V = 1`` everywhere when not given)::

    C = {p : M(p) = 1, V(p) = 1, d(p) >= m}

Scooping point::

    p* = argmax_{p in C} D(p)

Ties (densities within 1e-9 of the best) are broken by larger ``d(p)``, then by smaller Euclidean
distance to the centroid of ``M`` (in pixel coordinates), then by the lowest row-major index, so
the result is deterministic. ``d`` is measured to the food boundary only; ``V`` is a hard
constraint, not a boundary for ``d``.

If ``C`` is empty because no pixel of ``M * V`` reaches the margin, the search falls back to the
pixels of ``M * V`` with the largest ``d`` (the most interior ones), and reports this through
``ScoopPoint.margin_relaxed = True`` and ``ScoopPoint.margin_px = max d``; it is never silent.

Fullness of a bowl is the height of the food surface over the inner bottom divided by the bowl's
inner depth, clipped to [0, 1]. In simulation it can also be read as the fraction of particles
still in the bowl.

Only numpy and scipy.ndimage are used.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage

__all__ = [
    "TIE_TOL",
    "EmptyMaskError",
    "ScoopPoint",
    "boundary_distance",
    "fill_fraction_from_count",
    "fullness",
    "local_density",
    "scoop_point",
]

TIE_TOL: float = 1e-9
"""Values within this tolerance count as equal when comparing densities, distances and centroid distances."""

BoolImage = npt.NDArray[np.bool_]
FloatImage = npt.NDArray[np.float64]


#: the scoop point's neighbourhood side and boundary margin on a 128-px env-camera mask [px]: what the
#: demonstrations record and what the learned policy computes from its segmentation
SCOOP_POINT_R_PX = 9
SCOOP_POINT_M_PX = 4.0


class EmptyMaskError(ValueError):
    """The food mask (or its part inside the valid region) has no pixel to scoop from."""


@dataclass(frozen=True)
class ScoopPoint:
    """The chosen scooping point on a food mask of shape (H, W).

    Attributes:
        row: pixel row index in [0, H).
        col: pixel column index in [0, W).
        x: normalised horizontal position in (0, 1), ``(col + 0.5) / W`` (unitless).
        y: normalised vertical position in (0, 1), ``(row + 0.5) / H`` (unitless).
        density: local food density ``D(p*)`` in [0, 1], the fraction of food pixels in the
            ``r x r`` neighbourhood of the point (unitless).
        boundary_distance_px: ``d(p*)``, Euclidean distance in pixels from the point to the nearest
            non-food pixel (outside the image counts as non-food); >= 1 for any food pixel.
        margin_px: the boundary margin actually enforced, in pixels: the requested ``m``, or, when
            relaxed, the largest ``d`` available (which is < ``m``).
        margin_relaxed: True when no allowed food pixel satisfied ``d >= m`` and the search fell back
            to the most interior pixels.
    """

    row: int
    col: int
    x: float
    y: float
    density: float
    boundary_distance_px: float
    margin_px: float
    margin_relaxed: bool


def _as_bool_image(a: Any, name: str) -> BoolImage:
    """Convert ``a`` to a 2-D bool array of shape (H, W), or raise ValueError naming the shape.

    Accepts bool arrays and integer or float arrays whose values are all exactly 0 or 1. Anything
    else (e.g. a 0/255 image, a probability map, NaN) is rejected rather than thresholded silently.
    """
    try:
        arr = np.asarray(a)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{name} could not be converted to an array: {exc}") from exc
    if arr.ndim != 2:
        raise ValueError(
            f"{name} must be a 2-D (H, W) array, got shape {arr.shape}; "
            "pass a single-channel mask, e.g. mask[..., 0] or mask.any(axis=-1)"
        )
    if arr.dtype == np.bool_:
        return arr
    if np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating):
        if bool(np.all((arr == 0) | (arr == 1))):
            converted: BoolImage = np.asarray(arr == 1, dtype=np.bool_)
            return converted
        raise ValueError(
            f"{name} of shape {arr.shape} and dtype {arr.dtype} has values other than 0 and 1; "
            f"threshold it yourself (e.g. {name} > 0) before passing it"
        )
    raise ValueError(
        f"{name} of shape {arr.shape} has dtype {arr.dtype}, which is not convertible to bool; "
        "pass a bool array or a 0/1 integer array"
    )


def _as_int(value: Any) -> int | None:
    """Return ``value`` as an int if it is a true integer (not a bool, not a float), else None."""
    if isinstance(value, (bool, np.bool_)):
        return None
    try:
        return operator.index(value)
    except TypeError:
        return None


def _check_r(r: Any) -> int:
    """Return ``r`` as an int if it is an odd integer >= 1, else raise ValueError naming r."""
    r_int = _as_int(r)
    if r_int is None or r_int < 1 or r_int % 2 == 0:
        raise ValueError(f"r (neighbourhood side) must be an odd integer >= 1, got {r!r}")
    return r_int


def boundary_distance(mask: BoolImage) -> FloatImage:
    """Euclidean distance transform ``d`` of a food mask, treating outside the image as non-food.

    Args:
        mask: bool array (H, W), True = food.

    Returns:
        float64 array (H, W), in pixels: for food pixels the distance from the pixel centre to the
        centre of the nearest non-food pixel (>= 1); 0 for non-food pixels.
    """
    padded = np.pad(mask, 1, mode="constant", constant_values=False)
    dist: FloatImage = np.asarray(ndimage.distance_transform_edt(padded), dtype=np.float64)
    return dist[1:-1, 1:-1]


def local_density(mask: BoolImage, r: int) -> FloatImage:
    """Local food density ``D`` over the ``r x r`` neighbourhood of each pixel.

    Args:
        mask: bool array (H, W), True = food.
        r: odd neighbourhood side in pixels.

    Returns:
        float64 array (H, W) in [0, 1] (unitless): fraction of food pixels in the neighbourhood,
        with pixels outside the image counted as non-food. Values are exact multiples of 1/r^2.
    """
    mean = np.asarray(ndimage.uniform_filter(mask.astype(np.float64), size=r, mode="constant", cval=0.0))
    # The filter works in floating point; snap back to the exact count of food pixels.
    counts = np.rint(mean * (r * r))
    density: FloatImage = np.clip(counts / (r * r), 0.0, 1.0)
    return density


def scoop_point(mask: Any, *, r: int = 7, m: float = 4.0, valid: Any = None) -> ScoopPoint:
    """Pick the scooping point on a binary food mask (see the module docstring for the equations).

    Args:
        mask: bool array (H, W), True = target food (0/1 integer or float arrays are accepted).
        r: side in pixels of the square neighbourhood over which density is computed; odd, >= 1.
        m: boundary margin in pixels; candidates must have ``d >= m``. Finite, >= 0.
        valid: optional bool array (H, W) of the pixels the point may lie in, e.g. inside the bowl's
            inner wall minus a spoon margin. None means every pixel.

    Returns:
        The chosen ``ScoopPoint``; ``margin_relaxed`` says whether the margin had to be lowered.

    Raises:
        EmptyMaskError: the mask has no food pixel, or ``valid`` excludes every food pixel.
        ValueError: the mask or valid region is not a 2-D bool-convertible array, their shapes
            differ, ``r`` is not an odd integer >= 1, or ``m`` is negative or not finite.
    """
    food = _as_bool_image(mask, "mask")
    r_int = _check_r(r)
    m_f = float(m)
    if not math.isfinite(m_f) or m_f < 0.0:
        raise ValueError(f"m (boundary margin, pixels) must be finite and >= 0, got {m!r}")

    if not food.any():
        raise EmptyMaskError(
            f"food mask of shape {food.shape} is empty (no True pixel); check that segmentation found "
            "the target food and that the right class/label was selected"
        )

    allowed = food
    if valid is not None:
        valid_arr = _as_bool_image(valid, "valid")
        if valid_arr.shape != food.shape:
            raise ValueError(f"valid has shape {valid_arr.shape} but mask has shape {food.shape}; they must match")
        allowed = food & valid_arr
        if not allowed.any():
            raise EmptyMaskError(
                f"the valid region excludes every food pixel (mask has {int(food.sum())} food pixels, "
                "none inside valid); check the bowl/valid-region estimate and the spoon margin"
            )

    height, width = food.shape
    dist = boundary_distance(food)
    density = local_density(food, r_int)

    candidates = allowed & (dist >= m_f)
    relaxed = not bool(candidates.any())
    if relaxed:
        best_d = float(dist[allowed].max())
        candidates = allowed & (dist >= best_d - TIE_TOL)
        margin_px = best_d
    else:
        margin_px = m_f

    idx = np.flatnonzero(candidates)  # ascending row-major order
    dens = density.ravel()[idx]
    idx = idx[dens >= dens.max() - TIE_TOL]
    dd = dist.ravel()[idx]
    idx = idx[dd >= dd.max() - TIE_TOL]
    if idx.size > 1:
        food_rows, food_cols = np.nonzero(food)
        cy, cx = float(food_rows.mean()), float(food_cols.mean())
        rows, cols = np.divmod(idx, width)
        cdist = np.hypot(rows - cy, cols - cx)
        idx = idx[cdist <= cdist.min() + TIE_TOL]
    flat = int(idx[0])
    row, col = divmod(flat, width)

    return ScoopPoint(
        row=row,
        col=col,
        x=(col + 0.5) / width,
        y=(row + 0.5) / height,
        density=float(density[row, col]),
        boundary_distance_px=float(dist[row, col]),
        margin_px=margin_px,
        margin_relaxed=relaxed,
    )


def fullness(food_height_m: float, bowl_depth_m: float) -> float:
    """Fill level of a bowl: food surface height over the inner bottom divided by the inner depth.

    Args:
        food_height_m: height of the food surface above the bowl's inner bottom, metres.
        bowl_depth_m: inner depth of the bowl (inner bottom to rim), metres; > 0.

    Returns:
        Fill level in [0, 1] (unitless), clipped: below the bottom gives 0, above the rim gives 1.

    Raises:
        ValueError: an input is not finite, or ``bowl_depth_m <= 0``.
    """
    h = float(food_height_m)
    depth = float(bowl_depth_m)
    if not (math.isfinite(h) and math.isfinite(depth)):
        raise ValueError(
            f"fullness needs finite inputs, got food_height_m={food_height_m!r}, bowl_depth_m={bowl_depth_m!r}"
        )
    if depth <= 0.0:
        raise ValueError(f"bowl_depth_m must be > 0, got {bowl_depth_m!r}")
    return min(1.0, max(0.0, h / depth))


def fill_fraction_from_count(n_particles_now: int, n_particles_full: int) -> float:
    """Remaining fill fraction from particle counts (simulation).

    Args:
        n_particles_now: particles currently in the bowl, >= 0.
        n_particles_full: particles in the full bowl, > 0.

    Returns:
        ``n_particles_now / n_particles_full`` clipped to [0, 1] (unitless); more particles than
        the full count (e.g. food pushed back in) reads as full.

    Raises:
        ValueError: a count is not an integer, ``n_particles_full <= 0`` or ``n_particles_now < 0``.
    """
    now = _as_int(n_particles_now)
    full = _as_int(n_particles_full)
    if now is None:
        raise ValueError(f"n_particles_now must be an integer count, got {n_particles_now!r}")
    if full is None:
        raise ValueError(f"n_particles_full must be an integer count, got {n_particles_full!r}")
    if full <= 0:
        raise ValueError(f"n_particles_full must be > 0, got {full}")
    if now < 0:
        raise ValueError(f"n_particles_now must be >= 0, got {now}")
    return min(1.0, now / full)
