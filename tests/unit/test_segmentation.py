"""Target-food segmentation: iou, the classical segmenter, SAM's refusals, evaluate, imrl-segment-eval."""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from imrl_ctrl.cli import segment_eval
from policies.segmentation import (
    ClassicalSegmenter,
    Segmenter,
    SegmenterError,
    evaluate,
    iou,
)
from policies.segmentation_sam import SamSegmenter, choose_food_mask

SMOKE_FLOOR = 0.65
"""Mean IoU floor on the 48-px smoke renders (measured 0.756 on 32 images; the segmenter is tuned at 128 px)."""


def _ellipse(shape: tuple[int, int], cy: float, cx: float, ry: float, rx: float) -> np.ndarray:
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    return ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1.0


def _table(size: int = 128) -> np.ndarray:
    """A brown table under a smooth light gradient, (size, size, 3) float in [0, 255]."""
    yy, xx = np.mgrid[:size, :size] / size
    light = 0.8 + 0.35 * xx - 0.15 * yy
    return np.array([172.0, 122.0, 82.0])[None, None] * light[..., None]


def _bowl_image(bowl_rgb: tuple[int, int, int], food_rgb: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A bowl (outer ellipse, slightly darker inner wall) holding a textured food blob on the table."""
    img = _table()
    shape = img.shape[:2]
    img[_ellipse(shape, 64, 64, 42, 52)] = bowl_rgb
    img[_ellipse(shape, 62, 64, 36, 46)] = np.array(bowl_rgb) * 0.85
    food = _ellipse(shape, 66, 64, 24, 33)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    bumps = 0.85 + 0.15 * np.cos(yy * 1.3) * np.cos(xx * 1.3)  # particles' shading
    img[food] = (np.array(food_rgb)[None, None] * bumps[..., None])[food]
    return np.clip(img, 0, 255).round().astype(np.uint8), food


def test_iou_values_and_shape_check() -> None:
    a = np.zeros((4, 4), bool)
    a[:2] = True
    b = np.zeros((4, 4), bool)
    b[1:3] = True
    assert iou(a, a) == 1.0
    assert iou(a, ~a) == 0.0
    assert iou(a, b) == pytest.approx(4 / 12)
    assert iou(a, b) == iou(b, a)
    assert iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 1.0  # both empty: perfect agreement
    assert iou(np.zeros((3, 3), bool), np.eye(3, dtype=bool)) == 0.0
    with pytest.raises(SegmenterError, match=r"\(4, 4\).*\(4, 5\)"):
        iou(a, np.zeros((4, 5), bool))


@pytest.mark.parametrize(
    ("bowl_rgb", "food_rgb"),
    [((236, 236, 230), (230, 170, 40)), ((40, 80, 200), (235, 235, 235)), ((236, 236, 230), (20, 18, 16))],
    ids=["white_bowl_yellow_food", "blue_bowl_white_food", "white_bowl_black_food"],
)
def test_classical_finds_drawn_food(bowl_rgb: tuple[int, int, int], food_rgb: tuple[int, int, int]) -> None:
    image, food = _bowl_image(bowl_rgb, food_rgb)
    result = ClassicalSegmenter().analyse(image)
    assert result.reason == ""
    assert result.bowl[64, 64] and not result.bowl[2, 2]
    assert iou(result.food, food) > 0.9
    assert not (result.food & ~result.bowl).any()


def test_classical_without_a_bowl_returns_an_empty_mask_and_says_why() -> None:
    rng = np.random.default_rng(0)
    image = np.clip(_table() + rng.normal(0, 2.0, (128, 128, 3)), 0, 255).astype(np.uint8)
    result = ClassicalSegmenter().analyse(image)
    assert result.food.shape == (128, 128) and result.food.dtype == np.bool_
    assert not result.food.any() and not result.bowl.any()
    assert "no bowl" in result.reason
    assert not ClassicalSegmenter().segment(image).any()


def test_classical_is_deterministic_and_a_segmenter() -> None:
    image, _ = _bowl_image((236, 236, 230), (230, 170, 40))
    seg = ClassicalSegmenter()
    assert isinstance(seg, Segmenter)
    assert np.array_equal(seg.segment(image), seg.segment(image.copy()))


@pytest.mark.parametrize(
    "image",
    [
        np.zeros((64, 64, 3), np.float32),
        np.zeros((64, 64), np.uint8),
        np.zeros((64, 64, 4), np.uint8),
        np.zeros((10, 10, 3), np.uint8),
    ],
    ids=["float", "grey", "rgba", "tiny"],
)
def test_classical_rejects_bad_images(image: np.ndarray) -> None:
    with pytest.raises(SegmenterError, match=r"uint8|too small"):
        ClassicalSegmenter().segment(image)


def test_sam_without_checkpoint_says_where_to_get_one() -> None:
    for missing in (None, ""):
        with pytest.raises(SegmenterError, match=r"sam_vit_b_01ec64\.pth.*--sam-checkpoint"):
            SamSegmenter(missing)
    with pytest.raises(SegmenterError, match="sam_vit_h_4b8939"):
        SamSegmenter(None, "vit_h")
    with pytest.raises(SegmenterError, match="vit_b, vit_l, vit_h"):
        SamSegmenter("x.pth", "vit_xl")


def test_sam_missing_or_garbage_file_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "nope.pth"
    with pytest.raises(SegmenterError, match=rf"{re.escape(str(missing))}.*does not exist"):
        SamSegmenter(missing)
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"this is not a checkpoint" * 10)
    with pytest.raises(SegmenterError, match=rf"{re.escape(str(garbage))}.*not a readable PyTorch checkpoint"):
        SamSegmenter(garbage)
    other = tmp_path / "other.pth"
    torch.save({"encoder.weight": torch.zeros(2, 2)}, other)
    with pytest.raises(SegmenterError, match=rf"{re.escape(str(other))} is not a Segment Anything checkpoint"):
        SamSegmenter(other)


def test_sam_checkpoint_of_another_size_is_named(tmp_path: Path) -> None:
    ckpt = tmp_path / "large.pth"
    fake = {f"image_encoder.blocks.{i}.norm1.weight": torch.zeros(1) for i in range(24)}
    fake["image_encoder.patch_embed.proj.weight"] = torch.zeros(1024, 3, 1, 1)
    torch.save(fake, ckpt)
    with pytest.raises(
        SegmenterError, match=rf"{re.escape(str(ckpt))} does not match model type vit_b.*--sam-model-type vit_l"
    ):
        SamSegmenter(ckpt, "vit_b")


def test_choose_food_mask_prefers_the_food_over_the_bowl() -> None:
    bowl = _ellipse((64, 64), 32, 32, 25, 25)
    whole, food = bowl.copy(), _ellipse((64, 64), 33, 32, 12, 14)
    outside = np.zeros_like(bowl)
    outside[:, :20] = True
    masks = np.stack([whole, food, outside])
    assert choose_food_mask(masks, [0.99, 0.80, 0.95], bowl) == 1
    assert choose_food_mask(np.stack([whole, outside]), [0.9, 0.9], bowl) is None
    assert choose_food_mask(np.zeros((3, 64, 64), bool), [1.0, 1.0, 1.0], bowl) is None


class _Fixed:
    """A segmenter that returns the masks it was given, in order."""

    def __init__(self, masks: np.ndarray) -> None:
        self.masks, self.i = masks, 0

    def segment(self, image: np.ndarray) -> np.ndarray:
        self.i += 1
        return self.masks[self.i - 1]


def test_evaluate_groups_and_checks() -> None:
    gt = np.zeros((4, 8, 8), bool)
    gt[:, 2:6, 2:6] = True
    pred = gt.copy()
    pred[1] = False  # IoU 0
    pred[3, 2:4] = False  # IoU 0.5
    images = np.zeros((4, 8, 8, 3), np.uint8)
    done: list[int] = []
    rep = evaluate(_Fixed(pred), images, gt, {"food": np.array([0, 0, 1, 1])}, {"food": ["a", "b"]}, done.append)
    assert rep.per_image.tolist() == [1.0, 0.0, 1.0, 0.5]
    assert rep.mean == pytest.approx(0.625)
    assert rep.groups["food"]["a"].mean == pytest.approx(0.5) and rep.groups["food"]["b"].n == 2
    assert rep.n_empty == 1 and done == [1, 2, 3, 4]
    with pytest.raises(SegmenterError, match="group 'food'"):
        evaluate(_Fixed(pred), images, gt, {"food": np.zeros(3, int)})
    with pytest.raises(SegmenterError, match="4 images but 3 masks"):
        evaluate(_Fixed(pred), images, gt[:3])


def _cli_fails(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert segment_eval.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("imrl-segment-eval: error: ") and len(err.strip().splitlines()) == 1
    return err


def test_cli_missing_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none.hdf5"
    assert str(missing) in _cli_fails([str(missing), "--out", str(tmp_path / "o")], capsys)
    assert not (tmp_path / "o").exists()


def test_cli_wrong_layout_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.hdf5"
    with h5py.File(bad, "w") as f:
        f["images"] = np.zeros((2, 8, 8, 3), np.uint8)
    assert "imrl-food-images" in _cli_fails([str(bad)], capsys)
    text = tmp_path / "text.hdf5"
    text.write_text("not hdf5")
    assert "HDF5" in _cli_fails([str(text)], capsys)


@pytest.fixture(scope="module")
def smoke_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from imrl_ctrl.cli.food_images import main as food_images

    out = tmp_path_factory.mktemp("smoke") / "s.hdf5"
    assert food_images(["--smoke", "--out", str(out)]) == 0
    return out


@pytest.mark.sim
def test_classical_on_smoke_renders(smoke_file: Path) -> None:
    from policies.data import PROPERTIES, load_food_images

    data = load_food_images(smoke_file)
    assert data.masks is not None
    rep = evaluate(ClassicalSegmenter(), data.images, data.masks, {"property": data.property}, {"property": PROPERTIES})
    assert rep.mean > SMOKE_FLOOR, rep.groups
    assert set(rep.groups["property"]) <= set(PROPERTIES)


@pytest.mark.sim
def test_cli_on_smoke_renders(smoke_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval"
    assert segment_eval.main([str(smoke_file), "--split", "all", "--out", str(out), "--examples", "2"]) == 0
    report = json.loads((out / "segmentation_iou.json").read_text())
    assert report["n_images"] == 32 and report["mean_iou"] > SMOKE_FLOOR
    assert {"per_food", "per_bowl", "per_property", "per_food_bowl", "worst", "best"} <= set(report)
    assert (out / "segmentation_examples.png").stat().st_size > 10_000
    assert "mean IoU" in capsys.readouterr().out
    assert "only used with --segmenter sam" in _cli_fails(
        [str(smoke_file), "--sam-checkpoint", "x.pth", "--out", str(tmp_path / "x")], capsys
    )
    assert "--sam-checkpoint" in _cli_fails(
        [str(smoke_file), "--segmenter", "sam", "--out", str(tmp_path / "y")], capsys
    )


@pytest.mark.slow
def test_sam_runs_with_randomly_initialised_weights(tmp_path: Path) -> None:
    """The plumbing (load, prompt, choose) with untrained vit_b weights: masks come back, nothing leaks
    out of the bowl. Writes a 375 MB file and runs the image encoder on CPU (~30 s)."""
    from segment_anything import sam_model_registry

    ckpt = tmp_path / "random_vit_b.pth"
    torch.manual_seed(0)
    torch.save(sam_model_registry["vit_b"](checkpoint=None).state_dict(), ckpt)
    image, _ = _bowl_image((236, 236, 230), (230, 170, 40))
    result = SamSegmenter(ckpt, "vit_b").analyse(image)
    assert result.masks.shape == (3, 128, 128) and result.scores.shape == (3,)
    assert not (result.food & ~result.bowl).any()
    assert (result.chosen is None) == (result.reason != "")
