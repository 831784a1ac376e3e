"""imrl-food-images: labelled renders of every food x bowl x fill, with true masks and a scene-wise split."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from imrl_ctrl.cli.food_images import SMOKE
from imrl_ctrl.cli.food_images import main as food_images_main
from imrl_ctrl.config import load_food
from policies.data import PROPERTIES, load_food_images

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def smoke_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fi") / "smoke.hdf5"
    assert food_images_main(["--smoke", "--out", str(out)]) == 0
    return out


def test_every_condition_is_rendered_with_its_labels(smoke_file: Path) -> None:
    d = load_food_images(smoke_file)
    n_scenes = len(SMOKE["foods"]) * len(SMOKE["bowls"]) * len(SMOKE["fill_fractions"])
    assert len(d) == n_scenes * SMOKE["views_per_scene"]
    assert d.images.shape[1:] == (SMOKE["size_px"], SMOKE["size_px"], 3) and d.images.dtype == np.uint8
    assert d.foods == tuple(SMOKE["foods"]) and d.bowls == tuple(SMOKE["bowls"])
    for i in range(len(d)):  # the property label is the food config's
        assert PROPERTIES[d.property[i]] == load_food(d.foods[d.food[i]]).property
    assert set(np.unique(d.property)) == {0, 1, 2, 3}
    assert np.all((d.fullness > 0.0) & (d.fullness < 1.0))
    with h5py.File(smoke_file) as f:
        fill = f["fill_fraction"][()]
        assert json.loads(f.attrs["config"])["size_px"] == SMOKE["size_px"]
    for food in range(len(d.foods)):  # more food, fuller bowl (same bowl)
        for bowl in range(len(d.bowls)):
            sel = (d.food == food) & (d.bowl == bowl)
            lo, hi = d.fullness[sel & (fill < 0.5)], d.fullness[sel & (fill > 0.5)]
            assert lo.max() < hi.min()


def test_masks_are_the_food(smoke_file: Path) -> None:
    d = load_food_images(smoke_file)
    assert d.masks is not None
    frac = d.masks.reshape(len(d), -1).mean(1)
    assert np.all(frac > 0.005) and np.all(frac < 0.6)  # food is seen, and is not the whole image
    # under the mask the colour is the food's: compare red food (jello) with water
    jello, water = d.foods.index("jello"), d.foods.index("water")
    red = [d.images[i][d.masks[i]].mean(0) for i in np.flatnonzero(d.food == jello)]
    blue = [d.images[i][d.masks[i]].mean(0) for i in np.flatnonzero(d.food == water)]
    assert all(c[0] > c[2] + 40 for c in red)  # red over blue
    assert all(c[2] > c[0] for c in blue)


def test_heldout_split_is_whole_scenes_of_every_food(smoke_file: Path) -> None:
    d = load_food_images(smoke_file)
    for g in np.unique(d.group):  # every view of a scene is on the same side
        assert np.unique(d.heldout[d.group == g]).size == 1
    per_food = [int(np.unique(d.group[(d.food == f) & d.heldout]).size) for f in range(len(d.foods))]
    assert per_food == [round(SMOKE["holdout_fraction"] * 4)] * len(d.foods)


def test_same_seed_same_images(smoke_file: Path, tmp_path: Path) -> None:
    again = tmp_path / "again.hdf5"
    assert food_images_main(["--smoke", "--out", str(again)]) == 0
    a, b = load_food_images(smoke_file), load_food_images(again)
    assert np.array_equal(a.images, b.images) and np.array_equal(a.masks, b.masks)
    assert again.with_suffix(".png").stat().st_size > 1000  # the preview


def test_refuses_to_overwrite_and_bad_config(
    smoke_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert food_images_main(["--smoke", "--out", str(smoke_file)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("foods: [cereal]\nviews: 3\n")
    assert food_images_main(["--config", str(bad), "--out", str(tmp_path / "x.hdf5")]) == 2
    assert "unknown key 'views'" in capsys.readouterr().err
    bad.write_text("foods: [caviar]\n")
    assert food_images_main(["--config", str(bad), "--out", str(tmp_path / "x.hdf5")]) == 2
    assert "unknown food 'caviar'" in capsys.readouterr().err
