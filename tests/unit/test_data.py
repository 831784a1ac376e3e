"""Datasets: food-image files, real photos from a CSV, P x K batches, demo sequences, augmentation."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from PIL import Image

from policies.config import AugmentConfig
from policies.data import (
    PROPERTIES,
    Augment,
    DataError,
    Sequences,
    concat,
    load_food_images,
    load_real_photos,
    pk_batches,
    to_float,
)
from policies.embedding_metrics import knn_accuracy, knn_predict, silhouette, tsne_2d

torch.set_num_threads(1)


def test_pk_batches_hold_p_labels_times_k() -> None:
    labels = np.array([0] * 10 + [1] * 3 + [2] * 20 + [3] * 6)
    batches = pk_batches(labels, p=3, k=4, steps=20, rng=np.random.default_rng(0))
    assert len(batches) == 20
    for b in batches:
        assert b.shape == (12,)
        vals, counts = np.unique(labels[b], return_counts=True)
        assert vals.size == 3 and np.all(counts == 4)
    # a label with >= K items is drawn without replacement
    for b in batches:
        for c in (0, 2, 3):
            sel = b[labels[b] == c]
            assert sel.size in (0, np.unique(sel).size)


def test_pk_batches_need_two_properties() -> None:
    with pytest.raises(DataError, match="at least 2 physical properties"):
        pk_batches(np.zeros(5, np.int64), 2, 2, 1, np.random.default_rng(0))


def test_sequences_targets_are_original_positions() -> None:
    # frame t of the demo is filled with the value t: the drawn frames reveal where they came from
    t = 40
    frames = np.broadcast_to(np.arange(t, dtype=np.uint8)[:, None, None, None], (t, 4, 4, 3)).copy()
    seq = Sequences((frames,), ("demo_0",))
    out, order = seq.sample(np.random.default_rng(3), batch=16, n=4)
    assert out.shape == (16, 4, 4, 4, 3) and order.shape == (16, 4)
    for fr, od in zip(out, order, strict=True):
        times = fr[:, 0, 0, 0].astype(int)
        # sorting the shuffled frames by their target position restores time order
        assert np.all(np.diff(times[np.argsort(od)]) > 0)
        # one frame per quarter of the demo
        assert np.array_equal(np.sort(times) // 10, np.arange(4))
    assert any(not np.array_equal(od, np.arange(4)) for od in order)  # they really are shuffled


def test_sequences_too_short() -> None:
    with pytest.raises(DataError, match="4 frames"):
        Sequences((np.zeros((3, 2, 2, 3), np.uint8),), ("d",)).sample(np.random.default_rng(0), 1, 4)


def test_augment_shape_range_and_seeded() -> None:
    x = to_float(np.random.default_rng(0).integers(0, 256, (4, 40, 40, 3), dtype=np.uint8))
    aug = Augment(AugmentConfig(), 32)
    torch.manual_seed(7)
    a = aug(x)
    torch.manual_seed(7)
    b = aug(x)
    assert a.shape == (4, 3, 32, 32) and torch.equal(a, b)
    assert float(a.min()) >= 0.0 and float(a.max()) <= 1.0
    torch.manual_seed(8)
    assert not torch.equal(aug(x), a)


def test_augment_identity_when_everything_off() -> None:
    cfg = AugmentConfig(crop_scale=(1.0, 1.0), hflip=0.0, brightness=0.0, contrast=0.0, saturation=0.0, hue=0.0,
                        blur_p=0.0)
    x = to_float(np.random.default_rng(0).integers(0, 256, (2, 16, 16, 3), dtype=np.uint8))
    torch.testing.assert_close(Augment(cfg, 16)(x), x)


def test_augment_shift_translates_the_image_and_repeats_its_edge() -> None:
    cfg = AugmentConfig(crop_scale=(1.0, 1.0), hflip=0.0, brightness=0.0, contrast=0.0, saturation=0.0, hue=0.0,
                        blur_p=0.0, shift_px=3)
    x = to_float(np.random.default_rng(0).integers(0, 256, (16, 20, 20, 3), dtype=np.uint8))
    torch.manual_seed(0)
    out = Augment(cfg, 20)(x)
    moved = 0
    for img, src in zip(out, x, strict=True):
        padded = torch.nn.functional.pad(src[None], (3, 3, 3, 3), mode="replicate")[0]
        # the output is exactly one 20 x 20 window of the edge-padded image, at most 3 px off centre
        hits = [(dy, dx) for dy in range(7) for dx in range(7) if torch.equal(padded[:, dy:dy + 20, dx:dx + 20], img)]
        assert hits, "the shifted image is not a window of the padded one"
        moved += hits[0] != (3, 3)
    assert moved >= 8  # 49 offsets, 16 draws: nearly all of them move


def test_bc_augmentation_never_flips() -> None:
    from policies.config import BCDataConfig

    assert BCDataConfig().augment.hflip == 0.0
    with pytest.raises(ValueError, match="hflip must be 0"):
        BCDataConfig.model_validate({"augment": {"hflip": 0.5}})


def _write_photos(tmp_path: Path, rows: list[tuple[str, str, str, str]]) -> Path:
    rng = np.random.default_rng(0)
    for name, *_ in rows:
        Image.fromarray(rng.integers(0, 256, (30, 50, 3), dtype=np.uint8)).save(tmp_path / name)
    csv = tmp_path / "photos.csv"
    csv.write_text("file,food_type,property,fullness\n" + "".join(",".join(r) + "\n" for r in rows))
    return csv


def test_real_photos_loader(tmp_path: Path) -> None:
    rows = [(f"p{i}.png", food, prop, f"{0.1 * i:.1f}") for i, (food, prop) in
            enumerate([("rice", "granular"), ("milk", "liquid"), ("rice", "granular"), ("jello", "semi_solid"),
                       ("milk", "liquid")])]
    s = load_real_photos(_write_photos(tmp_path, rows), size_px=24, heldout_fraction=0.4)
    assert s.images.shape == (5, 24, 24, 3) and s.masks is None
    assert s.foods == ("jello", "milk", "rice")
    assert [s.foods[i] for i in s.food] == ["rice", "milk", "rice", "jello", "milk"]
    assert [PROPERTIES[i] for i in s.property] == ["granular", "liquid", "granular", "semi_solid", "liquid"]
    np.testing.assert_allclose(s.fullness, [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-6)
    assert int(s.heldout.sum()) == 2


@pytest.mark.parametrize(
    ("row", "message"),
    [
        (("p0.png", "rice", "crunchy", "0.5"), "line 2: property 'crunchy'"),
        (("p0.png", "rice", "granular", "lots"), "line 2: fullness 'lots'"),
        (("p0.png", "rice", "granular", "1.5"), "outside"),
    ],
)
def test_real_photos_errors_name_the_line(tmp_path: Path, row: tuple[str, str, str, str], message: str) -> None:
    with pytest.raises(DataError, match=message):
        load_real_photos(_write_photos(tmp_path, [row]), 16)


def test_real_photos_missing_image(tmp_path: Path) -> None:
    csv = tmp_path / "photos.csv"
    csv.write_text("file,food_type,property,fullness\nnope.jpg,rice,granular,0.5\n")
    with pytest.raises(DataError, match=r"cannot read image 'nope\.jpg'"):
        load_real_photos(csv, 16)


def _food_file(path: Path, complete: bool = True) -> Path:
    n, s = 6, 8
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "imrl-food-images/1"
        f.attrs["foods"] = json.dumps(["rice", "water"])
        f.attrs["properties"] = json.dumps(list(PROPERTIES))
        f.attrs["bowls"] = json.dumps(["white_circular"])
        f.attrs["complete"] = complete
        f["images"] = np.zeros((n, s, s, 3), np.uint8)
        f["masks"] = np.zeros((n, s, s), bool)
        for k in ("food", "property", "bowl", "scene"):
            f[k] = np.array([0, 0, 0, 1, 1, 1])
        f["fullness"] = np.linspace(0, 1, n).astype(np.float32)
        f["heldout"] = np.array([0, 0, 1, 0, 0, 1], bool)
    return path


def test_food_images_loader_and_concat(tmp_path: Path) -> None:
    a = load_food_images(_food_file(tmp_path / "a.hdf5"))
    assert len(a) == 6 and a.foods == ("rice", "water")
    assert len(a.subset(~a.heldout)) == 4
    b = a.subset(np.array([3, 4]))
    b = type(b)(**{**b.__dict__, "foods": ("milk", "water")})
    c = concat(a, b)
    assert c.foods == ("rice", "water", "milk")
    assert [c.foods[i] for i in c.food[-2:]] == ["water", "water"]


def test_food_images_loader_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="imrl-food-images --out"):
        load_food_images(tmp_path / "missing.hdf5")
    with pytest.raises(DataError, match="did not finish"):
        load_food_images(_food_file(tmp_path / "b.hdf5", complete=False))
    (tmp_path / "c.hdf5").write_text("not hdf5")
    with pytest.raises(DataError, match="not an HDF5 file"):
        load_food_images(tmp_path / "c.hdf5")


def test_knn_and_silhouette_see_separated_clusters() -> None:
    rng = np.random.default_rng(0)
    centres = np.eye(4)[:, :4] * 5
    labels = np.repeat(np.arange(4), 20)
    emb = centres[labels] + 0.1 * rng.normal(size=(80, 4))
    assert knn_accuracy(emb[::2], labels[::2], emb[1::2], labels[1::2]) == 1.0
    assert silhouette(emb, labels) > 0.8
    shuffled = rng.permutation(labels)
    assert knn_accuracy(emb[::2], shuffled[::2], emb[1::2], shuffled[1::2]) < 0.6
    assert silhouette(emb, shuffled) < 0.1
    assert knn_predict(emb, labels, emb[:1], k=1)[0] == 0
    xy = tsne_2d(emb, seed=0)
    assert xy.shape == (80, 2) and np.isfinite(xy).all()
