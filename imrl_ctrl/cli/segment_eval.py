"""``imrl-segment-eval``: IoU of a target-food segmenter against the rendered ground truth.

imrl-segment-eval DATA.hdf5 [--segmenter classical|sam] [--sam-checkpoint PATH] [--sam-model-type T]
                  [--device D] [--split heldout|train|all] [--limit N] [--out DIR]

Runs the segmenter (``policies/segmentation.py``) on every image of the split of an
``imrl-food-images`` file, prints the mean IoU per food x bowl and per property, and writes
``segmentation_iou.json`` (overall, per food, bowl, property and food/bowl, the worst and best
images, time per image) and ``segmentation_examples.png`` (the worst and best images with ground
truth and prediction, bar charts per food, bowl and property) to ``--out``. A missing or malformed
file, a missing SAM checkpoint, or a bad option: one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

PROG = "imrl-segment-eval"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="IoU of a target-food segmenter on rendered food images.")
    p.add_argument("data", type=Path, help="an imrl-food-images HDF5 file (e.g. data/food_images.hdf5)")
    p.add_argument("--segmenter", choices=("classical", "sam"), default="classical")
    p.add_argument("--sam-checkpoint", type=Path, help="SAM weights, e.g. sam_vit_b_01ec64.pth (only with sam)")
    p.add_argument("--sam-model-type", choices=("vit_b", "vit_l", "vit_h"), default="vit_b")
    p.add_argument("--device", default="cpu", help="torch device for SAM (cpu, cuda)")
    p.add_argument("--split", choices=("heldout", "train", "all"), default="heldout")
    p.add_argument("--limit", type=int, help="evaluate N images spread evenly over the split (quick checks)")
    p.add_argument("--examples", type=int, default=6, help="worst and best images shown in the PNG")
    p.add_argument("--out", type=Path, default=Path("runs/segment_eval"), help="output folder")
    return p


class UsageError(Exception):
    """A bad option combination or data file; main prints it as one line and returns 2."""


def load_split(path: Path, split: str, limit: int | None) -> tuple[Any, NDArray[np.int64]]:
    """The images of ``split`` (a ``FoodImages``) and their indices in the file."""
    from policies.data import DataError, load_food_images

    try:
        data = load_food_images(path)
    except DataError as err:
        raise UsageError(str(err)) from None
    except (KeyError, ValueError, OSError) as err:
        raise UsageError(f"{path}: not the imrl-food-images layout ({type(err).__name__}: {err})") from None
    if data.masks is None or data.masks.shape != data.images.shape[:3]:
        got = None if data.masks is None else data.masks.shape
        raise UsageError(f"{path}: masks of shape {got} do not match images of shape {data.images.shape}")
    if len(data) and (int(data.bowl.min()) < 0 or int(data.bowl.max()) >= len(data.bowls)):
        raise UsageError(f"{path}: bowl indices do not match attrs['bowls'] {list(data.bowls)}")
    which = {"heldout": data.heldout, "train": ~data.heldout, "all": np.ones(len(data), bool)}[split]
    idx = np.flatnonzero(which)
    if limit is not None:
        idx = idx[np.unique(np.linspace(0, len(idx) - 1, min(limit, len(idx))).round().astype(int))]
    if len(idx) == 0:
        raise UsageError(f"{path}: no images in the {split} split")
    return data.subset(idx), idx.astype(np.int64)


def build_segmenter(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    from policies.segmentation import ClassicalSegmenter

    if args.segmenter == "classical":
        if args.sam_checkpoint is not None:
            raise UsageError("--sam-checkpoint is only used with --segmenter sam")
        seg = ClassicalSegmenter()
        return seg, {"params": asdict(seg.params)}
    from policies.segmentation_sam import SamSegmenter

    seg_sam = SamSegmenter(args.sam_checkpoint, args.sam_model_type, device=args.device)
    return seg_sam, {"sam_checkpoint": str(args.sam_checkpoint), "sam_model_type": args.sam_model_type}


def _table(per: dict[str, Any]) -> dict[str, dict[str, float | int]]:
    return {k: {"mean_iou": round(v.mean, 4), "n": v.n} for k, v in per.items()}


def print_table(data: Any, scores: NDArray[np.float64], groups: dict[str, Any]) -> None:
    width = max(len(f) for f in data.foods) + 2
    cols = [max(len(b), 6) for b in data.bowls]
    print(f"{'food':{width}s}" + " ".join(f"{b:>{c}s}" for b, c in zip(data.bowls, cols, strict=True)) + "     all")
    for k, food in enumerate(data.foods):
        cells = []
        for b, c in zip(range(len(data.bowls)), cols, strict=True):
            sel = (data.food == k) & (data.bowl == b)
            cells.append(f"{scores[sel].mean():{c}.3f}" if sel.any() else " " * (c - 1) + "-")
        sel = data.food == k
        print(f"{food:{width}s}" + " ".join(cells) + (f"  {scores[sel].mean():6.3f}" if sel.any() else "       -"))
    means = [
        f"{scores[data.bowl == b].mean():{c}.3f}" if (data.bowl == b).any() else " " * (c - 1) + "-"
        for b, c in zip(range(len(data.bowls)), cols, strict=True)
    ]
    print(f"{'all':{width}s}" + " ".join(means) + f"  {scores.mean():6.3f}")
    print("property: " + ", ".join(f"{k} {v.mean:.3f} (n={v.n})" for k, v in groups["property"].items()))


def plot(
    path: Path,
    data: Any,
    preds: dict[int, NDArray[np.bool_]],
    scores: NDArray[np.float64],
    worst: list[int],
    best: list[int],
    groups: dict[str, Any],
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = worst + best
    ncol = max(len(shown), 3)
    fig = plt.figure(figsize=(1.45 * ncol, 1.45 * 3 + 3.2))
    grid = fig.add_gridspec(4, ncol, height_ratios=[1, 1, 1, 2.2])
    for j, i in enumerate(shown):
        img = data.images[i]
        for row, (title, mask) in enumerate((("image", None), ("truth", data.masks[i]), ("prediction", preds[i]))):
            ax = fig.add_subplot(grid[row, j])
            shade = img.copy()
            if mask is not None:
                shade[~mask] = (shade[~mask] * 0.3).astype(np.uint8)
            ax.imshow(shade)
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                kind = "worst" if j < len(worst) else "best"
                ax.set_title(
                    f"{kind} IoU {scores[i]:.2f}\n{data.foods[data.food[i]]}\n{data.bowls[data.bowl[i]]}", fontsize=6
                )
            if j == 0:
                ax.set_ylabel(title, fontsize=7)
    third = max(ncol // 3, 1)
    for k, name in enumerate(("food", "bowl", "property")):
        lo = k * third
        ax = fig.add_subplot(grid[3, lo : (lo + third) if k < 2 else ncol])
        items = groups[name]
        ax.bar(range(len(items)), [v.mean for v in items.values()], color="tab:blue")
        ax.set_xticks(range(len(items)), list(items), rotation=60, ha="right", fontsize=6)
        ax.set_ylim(0, 1)
        ax.set_title(f"mean IoU per {name}", fontsize=8)
        ax.tick_params(axis="y", labelsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from policies.segmentation import SegmenterError, evaluate

    try:
        if args.limit is not None and args.limit < 1:
            raise UsageError(f"--limit must be >= 1, got {args.limit}")
        if args.examples < 0:
            raise UsageError(f"--examples must be >= 0, got {args.examples}")
        data, file_idx = load_split(args.data, args.split, args.limit)
        segmenter, settings = build_segmenter(args)
        args.out.mkdir(parents=True, exist_ok=True)
    except (UsageError, SegmenterError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"{PROG}: error: cannot create {args.out}: {err.strerror}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    from policies.data import PROPERTIES

    nb = len(data.bowls)
    labels = {"food": data.food, "bowl": data.bowl, "property": data.property, "food_bowl": data.food * nb + data.bowl}
    names = {
        "food": data.foods,
        "bowl": data.bowls,
        "property": PROPERTIES,
        "food_bowl": [f"{f}/{b}" for f in data.foods for b in data.bowls],
    }
    bar = tqdm(total=len(data), desc=f"{args.segmenter} on {args.split}", unit="img", dynamic_ncols=True)
    done = [0]

    def progress(n: int) -> None:
        bar.update(n - done[0])
        done[0] = n

    try:
        report = evaluate(segmenter, data.images, data.masks, labels, names, progress)
    finally:
        bar.close()
    scores = report.per_image
    order = np.argsort(scores, kind="stable")
    k = min(args.examples, len(order) // 2) if len(order) > 1 else min(args.examples, len(order))
    worst, best = [int(i) for i in order[:k]], [int(i) for i in order[::-1][:k]]
    preds = {i: np.asarray(segmenter.segment(data.images[i]), dtype=bool) for i in worst + best}

    def case(i: int) -> dict[str, Any]:
        return {
            "index": int(file_idx[i]),
            "food": data.foods[data.food[i]],
            "bowl": data.bowls[data.bowl[i]],
            "iou": round(float(scores[i]), 4),
        }

    out = {
        "segmenter": args.segmenter,
        **settings,
        "data": str(args.data),
        "split": args.split,
        "n_images": len(data),
        "mean_iou": round(report.mean, 4),
        "median_iou": round(float(np.median(scores)), 4),
        "empty_predictions": report.n_empty,
        "zero_iou": int((scores == 0).sum()),
        "seconds_per_image": round(report.seconds_per_image, 5),
        **{f"per_{g}": _table(report.groups[g]) for g in ("food", "bowl", "property", "food_bowl")},
        "worst": [case(i) for i in worst],
        "best": [case(i) for i in best],
    }
    (args.out / "segmentation_iou.json").write_text(json.dumps(out, indent=2))
    plot(args.out / "segmentation_examples.png", data, preds, scores, worst, best, report.groups)
    print(
        f"{PROG}: {args.segmenter} on {len(data)} {args.split} images of {args.data}: mean IoU {report.mean:.3f} "
        f"({1000 * report.seconds_per_image:.0f} ms/image)"
    )
    print_table(data, scores, report.groups)
    print(f"wrote {args.out}/segmentation_iou.json and segmentation_examples.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
