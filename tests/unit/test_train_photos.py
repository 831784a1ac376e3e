"""Training on a folder of real photographs instead of renders (no sim, no demos)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from policies.config import RepresentationTrainConfig
from policies.train import load_trained, train_representation

torch.set_num_threads(1)


def test_train_on_photos_only(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rows = []
    # two foods of two properties, told apart by colour: red (semi_solid) and yellow (granular) photos
    for i in range(24):
        red = i % 2 == 0
        base = np.array([200, 30, 30] if red else [220, 200, 40], dtype=float)
        img = np.clip(base + rng.normal(0, 20, (40, 60, 3)), 0, 255).astype(np.uint8)
        Image.fromarray(img).save(tmp_path / f"p{i}.jpg")
        rows.append(f"p{i}.jpg,{'jello' if red else 'cereal'},{'semi_solid' if red else 'granular'},{i / 24:.3f}")
    (tmp_path / "photos.csv").write_text("file,food_type,property,fullness\n" + "\n".join(rows) + "\n")
    cfg = RepresentationTrainConfig.model_validate({
        "encoder": {"kind": "small_cnn", "input_size_px": 32},
        "losses": {"temporal": {"enabled": False}},
        "data": {"food_images": None, "demos": None, "real_photos_csv": str(tmp_path / "photos.csv"),
                 "real_photos_heldout_fraction": 0.25},
        "optim": {"epochs": 6, "steps_per_epoch": 4, "properties_per_batch": 2, "images_per_property": 4,
                  "lr": 3e-3},
    })
    res = train_representation(cfg, tmp_path / "run", progress=False, log=lambda _m: None)
    last = res.history[-1]
    assert last["heldout_property_knn_acc"] == 1.0  # colour separates the two properties
    assert last["heldout_food_acc"] == 1.0
    _model, cfg2, doc = load_trained(tmp_path / "run" / "checkpoints" / "last")
    assert doc["config"]["foods"] == ["cereal", "jello"] and cfg2 == cfg
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["images"] == {"train": 18, "heldout": 6}
