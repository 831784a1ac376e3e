"""``SamSegmenter``: Segment Anything (``segment-anything``) with weights from a path the user gives.

The one module that imports ``segment_anything`` (lazily, so nothing heavy loads until a SAM
segmenter is built) and calls ``torch.load`` on its checkpoints. Nothing is downloaded and there is
no fallback: no path, a missing file, a file that is not a checkpoint, or the weights of another
model size each raise ``SegmenterError`` naming the file and how to get the right one.

Prompt: the bowl region found by the classical segmenter (``policies.segmentation``, steps 1-2) as
a box, and one positive point at the most interior pixel of the classical food mask (the bowl
centroid when that mask is empty); SAM returns three masks with predicted IoUs. The food is the
highest-scoring mask that keeps >= 90 % of its area inside the bowl region and covers <= 30 % of
the 3-px band along the bowl outline (a mask over the rim is the bowl, not the food); when none
passes, the mask is empty and ``SamResult.reason`` says why. Without a bowl there is no prompt and
the mask is empty as well.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage as ndi

from policies.segmentation import ClassicalSegmenter, Floats, Image, Mask, SegmenterError, check_image

__all__ = ["SAM_CHECKPOINTS", "SamResult", "SamSegmenter", "choose_food_mask"]

SAM_CHECKPOINTS: dict[str, tuple[str, int, int]] = {
    "vit_b": ("sam_vit_b_01ec64.pth", 768, 12),
    "vit_l": ("sam_vit_l_0b3195.pth", 1024, 24),
    "vit_h": ("sam_vit_h_4b8939.pth", 1280, 32),
}
"""SAM model type -> (official checkpoint file name, image-encoder width, image-encoder depth)."""


@dataclass(frozen=True)
class SamResult:
    """What ``SamSegmenter.analyse`` found: the chosen food mask (H, W) bool, the bowl region used as
    the prompt box, SAM's three masks (3, H, W) and predicted IoUs (3,), the index chosen (None when
    no mask passed the checks, and then ``food`` is empty) and ``reason`` (empty, or why)."""

    food: Mask
    bowl: Mask
    masks: Mask
    scores: Floats
    chosen: int | None
    reason: str


def choose_food_mask(
    masks: Mask, scores: Sequence[float] | Floats, bowl: Mask, *, inside: float = 0.9, rim: float = 0.3
) -> int | None:
    """Index of the mask most likely to be the food, or None.

    masks: (K, H, W) bool candidates; scores: (K,) SAM's predicted IoU; bowl: (H, W) bool bowl region.
    A candidate must keep >= ``inside`` of its area inside the bowl and cover <= ``rim`` of the 3-px
    band along the bowl outline (the food never reaches the rim; the whole bowl does). The
    best-scoring candidate that passes wins.
    """
    band = bowl & ~ndi.binary_erosion(bowl, iterations=3)
    best: int | None = None
    for k, m in enumerate(np.asarray(masks, dtype=bool)):
        area = int(m.sum())
        if area == 0 or (m & bowl).sum() < inside * area or (m & band).sum() > rim * max(int(band.sum()), 1):
            continue
        if best is None or scores[k] > scores[best]:
            best = k
    return best


class SamSegmenter:
    """Segment Anything, prompted from the classical bowl detection (see the module docstring).

    checkpoint: path to the official weights of ``model_type`` (``SAM_CHECKPOINTS``); device: a torch
    device string. Raises SegmenterError when the path is missing, the file is not a checkpoint, or it
    belongs to another model type. Never falls back to another segmenter.
    """

    name = "sam"

    def __init__(
        self,
        checkpoint: str | Path | None,
        model_type: str = "vit_b",
        *,
        device: str = "cpu",
        classical: ClassicalSegmenter | None = None,
    ) -> None:
        if model_type not in SAM_CHECKPOINTS:
            raise SegmenterError(f"unknown SAM model type {model_type!r}; use one of {', '.join(SAM_CHECKPOINTS)}")
        official, width, depth = SAM_CHECKPOINTS[model_type]
        how = (
            f"download {official} (the {model_type} link in the segment-anything README, "
            "github.com/facebookresearch/segment-anything) on a machine with network and pass --sam-checkpoint PATH"
        )
        if checkpoint is None or str(checkpoint) == "":
            raise SegmenterError(f"the SAM segmenter needs a checkpoint file; {how}")
        path = Path(checkpoint)
        if not path.is_file():
            raise SegmenterError(f"SAM checkpoint {path} {'is a folder' if path.is_dir() else 'does not exist'}; {how}")
        state = _load_state(path, how)
        _check_sam_state(state, path, model_type, width, depth)
        from segment_anything import SamPredictor, sam_model_registry

        model = sam_model_registry[model_type](checkpoint=None)
        try:
            model.load_state_dict(state)
        except RuntimeError as err:
            first = str(err).strip().splitlines()[0]
            msg = f"SAM checkpoint {path} does not fit the {model_type} model ({first}); {how}"
            raise SegmenterError(msg) from None
        try:
            model.to(device).eval()
        except (RuntimeError, AssertionError, ValueError) as err:  # torch asserts when built without CUDA
            raise SegmenterError(f"cannot run SAM on device {device!r} ({err}); pass --device cpu") from None
        self.model_type, self.checkpoint = model_type, path
        self.classical = classical or ClassicalSegmenter()
        self._predictor = SamPredictor(model)

    def segment(self, image: Image) -> Mask:
        """image: (H, W, 3) uint8 RGB. Returns the food mask (H, W) bool; empty when no bowl is found."""
        return self.analyse(image).food

    def analyse(self, image: Image) -> SamResult:
        import torch

        img = check_image(image)
        first = self.classical.analyse(img)
        h, w = img.shape[:2]
        if not first.bowl.any():
            none = np.zeros((0, h, w), dtype=bool)
            return SamResult(first.food, first.bowl, none, np.zeros(0), None, first.reason)
        rows, cols = np.nonzero(first.bowl)
        if first.food.any():
            dt = np.asarray(ndi.distance_transform_edt(first.food))
            rc = np.unravel_index(int(np.argmax(dt)), dt.shape)
            r, c = int(rc[0]), int(rc[1])
        else:
            r, c = int(rows.mean()), int(cols.mean())
        with torch.inference_mode():
            self._predictor.set_image(np.ascontiguousarray(img))
            masks, scores, _ = self._predictor.predict(
                point_coords=np.array([[c, r]], dtype=np.float32),
                point_labels=np.array([1]),
                box=np.array([cols.min(), rows.min(), cols.max(), rows.max()], dtype=np.float32),
                multimask_output=True,
            )
        masks, scores = np.asarray(masks, dtype=bool), np.asarray(scores, dtype=np.float64)
        k = choose_food_mask(masks, scores, first.bowl)
        if k is None:
            reason = "none of SAM's masks stays inside the bowl without covering its rim"
            return SamResult(np.zeros((h, w), dtype=bool), first.bowl, masks, scores, None, reason)
        return SamResult(masks[k] & first.bowl, first.bowl, masks, scores, k, "")


def _load_state(path: Path, how: str) -> dict[str, Any]:
    """torch.load of a state dict, tensors only (``weights_only``: no pickled code runs) and onto the
    CPU (segment_anything's own ``build_sam`` calls torch.load without either)."""
    import torch

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a foreign file makes torch raise almost anything (UnpicklingError, IndexError, ...)
        first = f"{type(err).__name__}: {(str(err).strip().splitlines() or [''])[0][:160]}"
        raise SegmenterError(f"SAM checkpoint {path} is not a readable PyTorch checkpoint ({first}); {how}") from None
    if isinstance(state, dict) and isinstance(state.get("model"), dict):
        state = state["model"]
    if not isinstance(state, dict):
        raise SegmenterError(f"SAM checkpoint {path} holds a {type(state).__name__}, not a state dict; {how}")
    return state


def _check_sam_state(state: Mapping[str, Any], path: Path, model_type: str, width: int, depth: int) -> None:
    """Tell a checkpoint of another SAM size (or no SAM at all) before building the model."""
    weight = state.get("image_encoder.patch_embed.proj.weight")
    if weight is None or getattr(weight, "ndim", 0) != 4:
        raise SegmenterError(
            f"{path} is not a Segment Anything checkpoint (no image_encoder.patch_embed.proj.weight); "
            f"pass the official {SAM_CHECKPOINTS[model_type][0]}"
        )
    blocks = {k.split(".")[2] for k in state if k.startswith("image_encoder.blocks.")}
    found = [t for t, (_, wd, dp) in SAM_CHECKPOINTS.items() if wd == int(weight.shape[0]) and dp == len(blocks)]
    if (width, depth) != (int(weight.shape[0]), len(blocks)):
        other = f"it is a {found[0]} checkpoint: pass --sam-model-type {found[0]}" if found else "unknown SAM size"
        raise SegmenterError(f"SAM checkpoint {path} does not match model type {model_type} ({other})")
