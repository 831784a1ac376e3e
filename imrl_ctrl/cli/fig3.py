"""``imrl-fig3``: the paper's Fig. 3, t-SNE of food-image embeddings, with numbers.

imrl-fig3 --visual CKPT --visual-physical CKPT [--full CKPT] [--data FILE] [--out DIR] [--seed S]

Panels: (a) the ImageNet-pretrained encoder (no representation learning), (b) visual semantics
only (a checkpoint trained with L_CE), (c) visual + physical (L_CE + L_tri), and optionally (d) the
full IMRL representation. Each embedding (encoder features for (a), z_vp for the others) of the
held-out images is mapped to 2-D by t-SNE; rows colour the points by physical property and by
food type. How well each embedding groups is reported as 5-NN accuracy (training images as the
reference, held-out images as queries) and the silhouette score (cosine) on the held-out images.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from policies.data import FoodImages


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-fig3", description="t-SNE of food-image embeddings (the paper's Fig. 3).")
    p.add_argument("--visual", type=Path, required=True, help="checkpoint folder trained with L_CE only")
    p.add_argument("--visual-physical", type=Path, required=True, help="checkpoint folder trained with L_CE + L_tri")
    p.add_argument("--full", type=Path, help="optional: checkpoint of the full representation (all four losses)")
    p.add_argument("--data", type=Path, default=Path("data/food_images.hdf5"), help="imrl-food-images file")
    p.add_argument("--out", type=Path, default=Path("runs/fig3"), help="output folder")
    p.add_argument("--seed", type=int, default=0, help="t-SNE seed")
    return p


def scores(
    train_emb: NDArray[np.float64], test_emb: NDArray[np.float64], train: FoodImages, test: FoodImages
) -> dict[str, float]:
    """5-NN accuracy (training images as the reference) and silhouette of the held-out images."""
    from policies.embedding_metrics import knn_accuracy, silhouette

    return {
        "property_knn_acc": knn_accuracy(train_emb, train.property, test_emb, test.property),
        "food_knn_acc": knn_accuracy(train_emb, train.food, test_emb, test.food),
        "property_silhouette": silhouette(test_emb, test.property),
        "food_silhouette": silhouette(test_emb, test.food),
    }


def plot(path: Path, panels: list[tuple[str, NDArray[np.float64]]], test: FoodImages, foods: tuple[str, ...]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from policies.data import PROPERTIES

    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 8.4), squeeze=False)
    prop_colors = plt.get_cmap("tab10")
    food_colors = plt.get_cmap("tab20")
    for j, (title, xy) in enumerate(panels):
        for row, (labels, names, cmap) in enumerate(
            ((test.property, PROPERTIES, prop_colors), (test.food, foods, food_colors))
        ):
            ax = axes[row, j]
            for k, name in enumerate(names):
                sel = labels == k
                if sel.any():
                    ax.scatter(xy[sel, 0], xy[sel, 1], s=9, color=cmap(k % cmap.N), label=name)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(title if row == 0 else f"{title.split(':')[0]}: by food type", fontsize=9)
        if j == len(panels) - 1:
            axes[0, j].legend(fontsize=7, loc="best", markerscale=1.5)
            axes[1, j].legend(fontsize=6, loc="best", ncol=2, markerscale=1.5)
    fig.suptitle("t-SNE of held-out food-image embeddings (top: by physical property; bottom: by food type)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from policies.checkpoint import CheckpointError
    from policies.data import DataError, load_food_images
    from policies.embedding_metrics import tsne_2d
    from policies.encoders import build_encoder
    from policies.train import embed, load_trained

    try:
        images = load_food_images(args.data)
        models = [
            ("(b) visual semantics", load_trained(args.visual)),
            ("(c) visual + physical", load_trained(args.visual_physical)),
        ]
        if args.full:
            models.append(("(d) full IMRL", load_trained(args.full)))
    except (DataError, CheckpointError) as err:
        print(f"imrl-fig3: error: {err}", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(1)
    train, test = images.subset(~images.heldout), images.subset(images.heldout)
    if len(test) < 5:
        print(f"imrl-fig3: error: {args.data} has {len(test)} held-out images; t-SNE needs at least 5", file=sys.stderr)
        return 2
    cfg0 = models[0][1][1]
    from policies.representation import RepresentationModel

    enc = cfg0.encoder
    pre = RepresentationModel(
        build_encoder(enc.kind, weights_path=enc.weights_path, fine_tune=False), len(images.foods), cfg0.model
    )
    size = enc.input_size_px
    title_a = f"(a) {'untrained' if enc.kind == 'small_cnn' else 'pretrained'} {enc.kind}"
    embeddings: list[tuple[str, NDArray[np.float64], NDArray[np.float64]]] = [
        (title_a, embed(pre, train.images, size)["features"], embed(pre, test.images, size)["features"])
    ]
    for title, (model, cfg, _doc) in models:
        s = cfg.encoder.input_size_px
        embeddings.append((title, embed(model, train.images, s)["z_vp"], embed(model, test.images, s)["z_vp"]))
    args.out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {
        "data": str(args.data),
        "train_images": len(train),
        "heldout_images": len(test),
        "panels": {},
    }
    panels = []
    print(f"{'embedding':34s} {'prop 5-NN':>9s} {'food 5-NN':>9s} {'prop silh':>9s} {'food silh':>9s}")
    for title, e_train, e_test in embeddings:
        sc = scores(e_train, e_test, train, test)
        report["panels"][title] = sc
        print(
            f"{title:34s} {sc['property_knn_acc']:9.3f} {sc['food_knn_acc']:9.3f} "
            f"{sc['property_silhouette']:9.3f} {sc['food_silhouette']:9.3f}"
        )
        panels.append((f"{title}: prop 5-NN {sc['property_knn_acc']:.2f}", tsne_2d(e_test, seed=args.seed)))
    plot(args.out / "fig3.png", panels, test, images.foods)
    (args.out / "fig3.json").write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}/fig3.png and fig3.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
