"""Training of the representation stage: P x K batches of food images for L_CE, L_tri and L_full,
demonstration sequences for L_temp; held-out evaluation every epoch; resumable checkpoints.

Reproducible for a seed: epoch ``e`` draws its batches from ``numpy.random.default_rng([seed, e])``
and its augmentations from ``torch.manual_seed(seed * 1000 + e)``, so a run resumed after epoch
``e`` continues exactly as the uninterrupted run would.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policies.checkpoint import (
    CheckpointError,
    load_model_state,
    load_optimizer_state,
    read_checkpoint,
    save_checkpoint,
)
from policies.config import RepresentationTrainConfig
from policies.data import (
    PROPERTIES,
    Augment,
    DataError,
    FoodImages,
    Sequences,
    concat,
    load_food_images,
    load_real_photos,
    load_sequences,
    pk_batches,
    resize,
    to_float,
)
from policies.embedding_metrics import knn_accuracy
from policies.encoders import build_encoder
from policies.representation import RepresentationModel, compute_losses

EVAL_SEQUENCES = 64  # held-out temporal sequences per evaluation, drawn with a fixed seed
EVAL_BATCH = 64


@dataclass(frozen=True)
class TrainData:
    images: FoodImages
    train_seq: Sequences | None
    valid_seq: Sequences | None


def load_data(cfg: RepresentationTrainConfig) -> TrainData:
    d = cfg.data
    sets = []
    if d.food_images:
        sets.append(load_food_images(d.food_images))
    if d.real_photos_csv:
        size = sets[0].images.shape[1] if sets else cfg.encoder.input_size_px
        sets.append(load_real_photos(d.real_photos_csv, size, d.real_photos_heldout_fraction, cfg.optim.seed))
    if not sets:
        raise DataError("no training images: set data.food_images and/or data.real_photos_csv")
    images = sets[0] if len(sets) == 1 else concat(sets[0], sets[1])
    train_seq = valid_seq = None
    if cfg.losses.temporal.enabled:
        if not d.demos:
            raise DataError("losses.temporal is enabled but data.demos is not set: record demos (imrl-record) "
                            "or disable losses.temporal")
        train_seq = load_sequences(d.demos, "train")
        try:
            valid_seq = load_sequences(d.demos, "valid")
        except DataError:  # no valid demo in the file: frame order is then reported on the training demos
            valid_seq = None
    return TrainData(images, train_seq, valid_seq)


def build_model(cfg: RepresentationTrainConfig, n_foods: int, architecture_only: bool = False) -> RepresentationModel:
    """The model of ``cfg``; ``architecture_only`` skips reading pretrained weights (a checkpoint follows)."""
    e = cfg.encoder
    enc = build_encoder(e.kind, weights_path=e.weights_path, fine_tune=e.fine_tune, architecture_only=architecture_only)
    return RepresentationModel(enc, n_foods, cfg.model)


def _optimizer(model: RepresentationModel, cfg: RepresentationTrainConfig) -> torch.optim.Optimizer:
    o = cfg.optim
    enc = [p for p in model.encoder.parameters() if p.requires_grad]
    heads = [p for n, p in model.named_parameters() if not n.startswith("encoder.")]
    groups: list[dict[str, Any]] = [{"params": heads, "lr": o.lr}]
    if enc:
        groups.append({"params": enc, "lr": o.lr * o.encoder_lr_scale})
    return torch.optim.AdamW(groups, weight_decay=o.weight_decay)


@torch.no_grad()
def embed(model: RepresentationModel, images: np.ndarray, size_px: int) -> dict[str, np.ndarray]:
    """Features, z_vp, food logits and fullness of (N, S, S, 3) uint8 images, in eval mode."""
    model.eval()
    out: dict[str, list[np.ndarray]] = {"features": [], "z_vp": [], "food_logits": [], "fullness": []}
    for i in range(0, len(images), EVAL_BATCH):
        x = resize(to_float(images[i : i + EVAL_BATCH]), size_px)
        f = model.features(x)
        z = model.z_vp(f)
        out["features"].append(f.numpy())
        out["z_vp"].append(z.numpy())
        out["food_logits"].append(model.food_logits(f).numpy())
        out["fullness"].append(model.fullness(f).numpy())
    return {k: np.concatenate(v) for k, v in out.items()}


@torch.no_grad()
def frame_order_accuracy(model: RepresentationModel, seq: Sequences, n: int, size_px: int, seed: int) -> float:
    """Fraction of held-out shuffled frames whose original position is predicted exactly."""
    model.eval()
    frames, order = seq.sample(np.random.default_rng(seed), EVAL_SEQUENCES, n)
    b = frames.shape[0]
    x = resize(to_float(frames.reshape(-1, *frames.shape[2:])), size_px)
    zu = model.z_u(model.features(x)).reshape(b, n, -1)
    pred = model.order_logits(zu).argmax(-1).numpy()
    return float(np.mean(pred == order))


def evaluate(model: RepresentationModel, data: TrainData, cfg: RepresentationTrainConfig) -> dict[str, float]:
    """Held-out metrics: food-type accuracy (the CE head), physical-property 5-NN accuracy on z_vp
    (training images as reference), fullness MAE, frame-order accuracy on the valid demos."""
    size = cfg.encoder.input_size_px
    im = data.images
    train, test = im.subset(~im.heldout), im.subset(im.heldout)
    if len(test) == 0:
        return {}
    e_test, e_train = embed(model, test.images, size), embed(model, train.images, size)
    m = {
        "food_acc": float(np.mean(e_test["food_logits"].argmax(1) == test.food)),
        "property_knn_acc": knn_accuracy(e_train["z_vp"], train.property, e_test["z_vp"], test.property),
        "fullness_mae": float(np.mean(np.abs(e_test["fullness"] - test.fullness))),
    }
    return m


def evaluate_order(model: RepresentationModel, data: TrainData, cfg: RepresentationTrainConfig) -> dict[str, float]:
    """Frame-order accuracy on the valid demos (``heldout_``), or on the training demos (``train_``)
    when the file has no valid demo (e.g. the 3 demos of a smoke recording)."""
    n, size = cfg.model.temporal_frames, cfg.encoder.input_size_px
    if data.valid_seq is not None:
        return {"heldout_frame_order_acc": frame_order_accuracy(model, data.valid_seq, n, size, 12345)}
    if data.train_seq is not None:
        return {"train_frame_order_acc": frame_order_accuracy(model, data.train_seq, n, size, 12345)}
    return {}


@dataclass
class TrainResult:
    out: Path
    history: list[dict[str, Any]]
    seconds: float


def _config_doc(cfg: RepresentationTrainConfig, data: TrainData) -> dict[str, Any]:
    return {"train": cfg.model_dump(mode="json"), "foods": list(data.images.foods), "properties": list(PROPERTIES)}


def _without_epochs(doc: dict[str, Any]) -> dict[str, Any]:
    d = json.loads(json.dumps(doc))
    d["train"]["optim"].pop("epochs", None)
    return d


def train_representation(
    cfg: RepresentationTrainConfig,
    out: Path,
    *,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Train into ``out`` (metrics.csv, checkpoints/last, summary.json). ``resume`` continues from
    ``out/checkpoints/last``; without it an existing checkpoint there is an error (nothing is lost)."""
    torch.set_num_threads(cfg.optim.threads)
    ckpt = out / "checkpoints" / "last"
    if (ckpt / "checkpoint.json").exists() and not resume:
        raise CheckpointError(f"{ckpt} exists: pass --resume to continue it, or choose another --out")
    data = load_data(cfg)
    train = data.images.subset(~data.images.heldout)
    if len(train) == 0:
        raise DataError("every image is held out: lower holdout_fraction")
    torch.manual_seed(cfg.optim.seed)
    model = build_model(cfg, len(data.images.foods))
    opt = _optimizer(model, cfg)
    history: list[dict[str, Any]] = []
    start = 0
    if resume:
        doc = read_checkpoint(ckpt)
        if _without_epochs(doc["config"]) != _without_epochs(_config_doc(cfg, data)):
            raise CheckpointError(
                f"{ckpt} was trained with another config or data; resume with the same ones (only optim.epochs may "
                "change, to train longer)"
            )
        load_model_state(ckpt, model)
        load_optimizer_state(ckpt, opt, doc)
        history = list(doc["meta"]["history"])
        start = int(doc["meta"]["epoch"]) + 1
        log(f"resuming {ckpt} after epoch {start}")
    out.mkdir(parents=True, exist_ok=True)
    o = cfg.optim
    batch = o.properties_per_batch * o.images_per_property
    steps = o.steps_per_epoch or max(1, math.ceil(len(train) / batch))
    aug = Augment(cfg.augment, cfg.encoder.input_size_px)
    t0 = time.perf_counter()
    from tqdm import tqdm

    for epoch in range(start, o.epochs):
        rng = np.random.default_rng([o.seed, epoch])
        torch.manual_seed(o.seed * 1000 + epoch)
        model.train()
        sums: dict[str, float] = {}
        te = time.perf_counter()
        bar = tqdm(pk_batches(train.property, o.properties_per_batch, o.images_per_property, steps, rng),
                   desc=f"epoch {epoch + 1}/{o.epochs}", unit="step", disable=not progress, dynamic_ncols=True)
        for idx in bar:
            x = aug(to_float(train.images[idx]))
            seqs = order = None
            if data.train_seq is not None:
                fr, od = data.train_seq.sample(rng, o.sequences_per_batch, cfg.model.temporal_frames)
                seqs = aug(to_float(fr.reshape(-1, *fr.shape[2:]))).reshape(*fr.shape[:2], 3, *x.shape[-2:])
                order = torch.as_tensor(od)
            losses = compute_losses(model, cfg.losses, x, torch.as_tensor(train.food[idx]),
                                    torch.as_tensor(train.property[idx]), torch.as_tensor(train.fullness[idx]),
                                    seqs, order)
            opt.zero_grad(set_to_none=True)
            losses.total.backward()
            opt.step()
            for k, v in {"loss": float(losses.total.detach()), **losses.terms}.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.set_postfix({k: f"{v:.3f}" for k, v in losses.terms.items()})
        bar.close()
        row: dict[str, Any] = {"epoch": epoch + 1, **{k: v / steps for k, v in sums.items()}}
        row["train_seconds"] = time.perf_counter() - te
        row.update({f"heldout_{k}": v for k, v in evaluate(model, data, cfg).items()})
        row.update(evaluate_order(model, data, cfg))
        history.append(row)
        log("  ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
        write_csv(out / "metrics.csv", history)
        save_checkpoint(ckpt, model, _config_doc(cfg, data), {"epoch": epoch, "history": history}, opt)
    if o.epochs == 0 and not resume:  # no representation learning: what the pretrained encoder alone gives
        row = {"epoch": 0, **{f"heldout_{k}": v for k, v in evaluate(model, data, cfg).items()},
               **evaluate_order(model, data, cfg)}
        history.append(row)
        log("no representation learning (optim.epochs 0): " + "  ".join(f"{k} {v:.4g}" for k, v in row.items()))
        write_csv(out / "metrics.csv", history)
        save_checkpoint(ckpt, model, _config_doc(cfg, data), {"epoch": -1, "history": history}, opt)
    seconds = time.perf_counter() - t0
    summary = {"epochs": o.epochs, "seconds_this_session": seconds, "final": history[-1] if history else None,
               "history": history, "checkpoint": str(ckpt), "config": cfg.model_dump(mode="json"),
               "images": {"train": len(train), "heldout": int(data.images.heldout.sum())}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return TrainResult(out, history, seconds)


def write_csv(path: Path, history: list[dict[str, Any]]) -> None:
    keys = list(dict.fromkeys(k for row in history for k in row))
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(history)


def load_trained(folder: str | Path) -> tuple[RepresentationModel, RepresentationTrainConfig, dict[str, Any]]:
    """A trained model (eval mode) from a checkpoint folder, with its config and JSON document."""
    doc = read_checkpoint(folder)
    cfg = RepresentationTrainConfig.model_validate(doc["config"]["train"])
    model = build_model(cfg, len(doc["config"]["foods"]), architecture_only=True)
    load_model_state(folder, model)
    model.eval()
    return model, cfg, doc
