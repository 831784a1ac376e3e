"""``imrl-food-images``: render the labelled food-image set (food, property, fullness, mask).

imrl-food-images [--config NAME|PATH] [--out PATH] [--overwrite] [--smoke]
                 [--engine local|ray] [--ray-address ADDR] [--workers N]

Scenes render in this process, or in parallel (``--workers`` local processes, or one Ray task per
scene with ``--engine ray``); the driver appends each to the file in scene order, so the file is
the same whatever the engine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from imrl_ctrl.config import ConfigError, FoodImagesConfig, load_bowl, load_food, load_food_images, load_robot
from imrl_ctrl.engine import EngineError, add_engine_args, engine_from_args

SMOKE = {
    "foods": ["cereal", "water", "jello", "soup"],  # one food of each physical property
    "bowls": ["white_circular", "small_blue_circular"],
    "fill_fractions": [0.3, 0.6],
    "views_per_scene": 2,
    "size_px": 48,
    "holdout_fraction": 0.25,
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-food-images", description="Render labelled food images from the sim.")
    p.add_argument("--config", default="default", help="a name in configs/food_images/ or a YAML path")
    p.add_argument("--out", type=Path, default=Path("data/food_images.hdf5"), help="output HDF5 file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--smoke", action="store_true", help="a tiny set (4 foods, 2 bowls, 2 fills, 48 px) for tests")
    add_engine_args(p, "scenes")
    return p


def resolve(args: argparse.Namespace) -> FoodImagesConfig:
    cfg = load_food_images(args.config)
    if args.smoke:
        cfg = FoodImagesConfig.model_validate({**cfg.model_dump(), **SMOKE})
    for name in cfg.foods:
        load_food(name)
    for name in cfg.bowls:
        load_bowl(name)
    return cfg


def write_preview(path: Path, out: Path, per_row: int = 8, rows: int = 4) -> Path | None:
    """A PNG of the first image of evenly spaced scenes, each above its mask outline."""
    import h5py
    from PIL import Image

    with h5py.File(path, "r") as f:
        n = f["images"].shape[0]
        if n == 0:
            return None
        idx = np.unique(np.linspace(0, n - 1, per_row * rows).astype(int))
        imgs, masks = f["images"][idx], f["masks"][idx]
    tiles = []
    for img, m in zip(imgs, masks, strict=True):
        shade = img.copy()
        shade[~m] = (shade[~m] * 0.35).astype(np.uint8)
        tiles.append(np.concatenate([img, shade], axis=0))
    while len(tiles) % per_row:
        tiles.append(np.zeros_like(tiles[0]))
    grid = np.concatenate([np.concatenate(tiles[r : r + per_row], axis=1) for r in range(0, len(tiles), per_row)])
    Image.fromarray(grid).save(out)
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = resolve(args)
        robot = load_robot("ur3e")
        engine = engine_from_args(args, args.workers)
    except ConfigError as err:
        print(f"imrl-food-images: error: {err}", file=sys.stderr)
        return 2
    if args.out.exists() and not args.overwrite:
        print(f"imrl-food-images: error: {args.out} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        print(f"imrl-food-images: error: cannot create {args.out.parent}: {err.strerror}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    from imrl_ctrl.sim.food_images import SceneImages, generate, plan_scenes

    jobs = plan_scenes(cfg)
    print(
        f"imrl-food-images: {len(jobs)} scenes x {cfg.views_per_scene} views at {cfg.size_px} px "
        f"({sum(j.heldout for j in jobs)} scenes held out) -> {args.out}"
    )
    bar = tqdm(total=len(jobs), desc="scenes", unit="scene", dynamic_ncols=True)

    def on_scene(s: SceneImages) -> None:
        bar.set_postfix_str(f"{s.job.food} in {s.job.bowl}, fill {s.job.fill_fraction:.2f}")
        bar.update(1)

    t0 = time.perf_counter()
    try:
        n = generate(cfg, robot, args.out, on_scene, engine)
    except EngineError as err:  # no Ray cluster at the address
        print(f"imrl-food-images: error: {err}", file=sys.stderr)
        return 2
    finally:
        bar.close()
    preview = write_preview(args.out, args.out.with_suffix(".png"))
    print(
        f"wrote {n} images to {args.out} ({args.out.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.0f} s"
        + (f"; preview {preview}" if preview else "")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
