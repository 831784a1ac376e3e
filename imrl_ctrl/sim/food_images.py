"""Labelled food images rendered from the sim: the stand-in for the paper's labelled internet photos.

Every food x bowl x fill fraction of a ``FoodImagesConfig`` is one scene (its own seed): the food
settles in the bowl, the arm is turned away from it, and the scene is rendered from
``views_per_scene`` free-camera poses under varied lighting. Each image carries its food type,
physical property, bowl, fullness (``imrl_ctrl/sim/labels.py``) and the ground-truth target-food
mask (MuJoCo segmentation rendering).

The file (HDF5, read by ``policies.data.FoodImageSet`` with h5py alone)::

    images        (N, S, S, 3) uint8   RGB
    masks         (N, S, S)    bool    target food
    food          (N,) int16   index into attrs["foods"]
    property      (N,) int16   index into attrs["properties"]
    bowl          (N,) int16   index into attrs["bowls"]
    fullness      (N,) float32 food surface height over the inner depth, [0, 1]
    fill_fraction (N,) float32 the scene's fill of the bowl's volume
    scene         (N,) int32   scene index (views of one scene share it)
    heldout       (N,) bool    the test split: whole scenes, ``holdout_fraction`` of every food's
    camera        (N, 5) float32 distance [m], elevation [deg], azimuth [deg], fovy [deg], light
    attrs: foods, properties, bowls (JSON lists), config (JSON), format "imrl-food-images/1"
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import h5py
import mujoco
import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import FoodImagesConfig, RobotConfig, available, load_bowl, load_food
from imrl_ctrl.engine import Engine, OrderedSink, init_worker, run_tasks
from imrl_ctrl.sim.cameras import Cameras
from imrl_ctrl.sim.labels import scene_labels
from imrl_ctrl.sim.scene import SceneSpec, World
from policies.vocab import FOOD_IMAGES_FORMAT, PROPERTIES


@dataclass(frozen=True)
class SceneJob:
    index: int
    food: str
    bowl: str
    fill_fraction: float
    seed: int
    heldout: bool


def plan_scenes(cfg: FoodImagesConfig) -> list[SceneJob]:
    """Every food x bowl x fill, each with its own seed; ``holdout_fraction`` of each food's scenes
    (drawn with the config's seed) are held out."""
    foods = cfg.foods or available("foods")
    bowls = cfg.bowls or available("bowls")
    rng = np.random.default_rng(cfg.seed)
    jobs: list[SceneJob] = []
    for food in foods:
        combos = [(b, f) for b in bowls for f in cfg.fill_fractions]
        n_out = round(cfg.holdout_fraction * len(combos))
        out = set(rng.choice(len(combos), size=n_out, replace=False).tolist()) if n_out else set()
        for k, (bowl, fill) in enumerate(combos):
            i = len(jobs)
            jobs.append(SceneJob(i, food, bowl, fill, cfg.seed * 100_003 + i, k in out))
    return jobs


def _park_arm(world: World, robot: RobotConfig) -> None:
    """Turn the arm away from the bowl (shoulder pan + pi from the home seed), so photos show the bowl."""
    q = np.array(robot.home_seed_q_rad, dtype=float)
    q[0] += np.pi
    world.robot.teleport(world.data, q)


def _free_camera(cfg: FoodImagesConfig, world: World, rng: np.random.Generator) -> tuple[mujoco.MjvCamera, list[float]]:
    v = cfg.view
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    jitter = rng.uniform(-v.lookat_jitter_m, v.lookat_jitter_m, size=2)
    centre = world.bowl_origin_m + np.array([jitter[0], jitter[1], world.bowl.inner_bottom_z_m])
    cam.lookat[:] = centre
    cam.distance = rng.uniform(*v.distance_m)
    cam.elevation = rng.uniform(*v.elevation_deg)
    cam.azimuth = rng.uniform(*v.azimuth_deg)
    fovy = rng.uniform(*v.fovy_deg)
    return cam, [cam.distance, cam.elevation, cam.azimuth, fovy]


def _set_lighting(model: mujoco.MjModel, cfg: FoodImagesConfig, rng: np.random.Generator) -> float:
    li = cfg.lighting
    model.vis.headlight.ambient[:] = rng.uniform(*li.ambient)
    model.vis.headlight.diffuse[:] = rng.uniform(*li.diffuse)
    top = float(rng.uniform(*li.top_light))
    model.light_diffuse[:] = top
    return top


@dataclass(frozen=True)
class SceneImages:
    job: SceneJob
    images: NDArray[np.uint8]  # (V, S, S, 3)
    masks: NDArray[np.bool_]  # (V, S, S)
    fullness: float
    camera: NDArray[np.float32]  # (V, 5)


def render_scene(cfg: FoodImagesConfig, robot: RobotConfig, job: SceneJob) -> SceneImages:
    """Build, settle and photograph one scene."""
    world = World(SceneSpec(load_bowl(job.bowl), load_food(job.food), job.fill_fraction, job.seed, cfg.sim))
    _park_arm(world, robot)
    world.settle(cfg.settle_s)
    labels = scene_labels(world)
    rng = np.random.default_rng(job.seed)
    cams = Cameras(world.model, cfg.size_px)
    images, masks, camera = [], [], []
    try:
        ids = world.food_geom_ids()
        for _ in range(cfg.views_per_scene):
            cam, params = _free_camera(cfg, world, rng)
            world.model.vis.global_.fovy = params[3]
            params.append(_set_lighting(world.model, cfg, rng))
            images.append(cams.render(world.data, cam))
            masks.append(cams.render_mask(world.data, cam, ids))
            camera.append(params)
    finally:
        cams.close()
    return SceneImages(job, np.stack(images), np.stack(masks), labels.fullness, np.asarray(camera, np.float32))


class FoodImageWriter:
    """Appends scenes to the HDF5 file as they are rendered (a crash keeps what was written)."""

    def __init__(self, path: Path, cfg: FoodImagesConfig, foods: list[str], bowls: list[str]) -> None:
        self.foods, self.bowls = foods, bowls
        s = cfg.size_px
        self._f = h5py.File(path, "w")
        self._f.attrs["format"] = FOOD_IMAGES_FORMAT
        self._f.attrs["foods"] = json.dumps(foods)
        self._f.attrs["properties"] = json.dumps(list(PROPERTIES))
        self._f.attrs["bowls"] = json.dumps(bowls)
        self._f.attrs["config"] = cfg.model_dump_json()
        gz = {"compression": "gzip", "compression_opts": 4}
        self._d = {
            "images": self._f.create_dataset(
                "images", (0, s, s, 3), np.uint8, maxshape=(None, s, s, 3), chunks=(1, s, s, 3), **gz
            ),
            "masks": self._f.create_dataset("masks", (0, s, s), bool, maxshape=(None, s, s), chunks=(1, s, s), **gz),
        }
        for name, dt in (
            ("food", np.int16),
            ("property", np.int16),
            ("bowl", np.int16),
            ("fullness", np.float32),
            ("fill_fraction", np.float32),
            ("scene", np.int32),
            ("heldout", bool),
        ):
            self._d[name] = self._f.create_dataset(name, (0,), dt, maxshape=(None,))
        self._d["camera"] = self._f.create_dataset("camera", (0, 5), np.float32, maxshape=(None, 5))
        self.count = 0

    def append(self, s: SceneImages, food_property: str) -> None:
        v = s.images.shape[0]
        n0, n1 = self.count, self.count + v
        per_image = {
            "images": s.images,
            "masks": s.masks,
            "food": np.full(v, self.foods.index(s.job.food)),
            "property": np.full(v, PROPERTIES.index(food_property)),
            "bowl": np.full(v, self.bowls.index(s.job.bowl)),
            "fullness": np.full(v, s.fullness),
            "fill_fraction": np.full(v, s.job.fill_fraction),
            "scene": np.full(v, s.job.index),
            "heldout": np.full(v, s.job.heldout),
            "camera": s.camera,
        }
        for name, arr in per_image.items():
            ds = self._d[name]
            ds.resize(n1, axis=0)
            ds[n0:n1] = arr
        self.count = n1
        self._f.flush()

    def close(self, complete: bool) -> None:
        """Close the file; ``complete`` marks it finished (a reader refuses an unfinished one)."""
        self._f.attrs["complete"] = complete
        self._f.close()


def generate(
    cfg: FoodImagesConfig,
    robot: RobotConfig,
    out: Path,
    on_scene: Callable[[SceneImages], None] | None = None,
    engine: Engine | None = None,
) -> int:
    """Render every scene of ``cfg`` into ``out`` on ``engine`` (default: this process); returns
    the number of images. ``on_scene`` sees each scene as it finishes; the file gets them in
    scene order (one that finishes early waits for those before it)."""
    jobs = plan_scenes(cfg)
    foods = list(dict.fromkeys(j.food for j in jobs))
    bowls = list(dict.fromkeys(j.bowl for j in jobs))
    props = {f: load_food(f).property for f in foods}
    writer = FoodImageWriter(out, cfg, foods, bowls)
    sink: OrderedSink[SceneImages] = OrderedSink(lambda s: writer.append(s, props[s.job.food]), lambda s: s.job.index)

    def finished(scene: SceneImages) -> None:
        sink(scene)
        if on_scene is not None:
            on_scene(scene)

    try:
        run_tasks(
            partial(render_scene, cfg, robot),
            jobs,
            engine or Engine(),
            finished,
            initializer=init_worker,
            label=lambda j: f"scene {j.index} ({j.food} in {j.bowl}, fill {j.fill_fraction})",
        )
    finally:
        writer.close(complete=writer.count == len(jobs) * cfg.views_per_scene)
    return writer.count
